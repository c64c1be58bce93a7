#!/bin/sh
# PID 1 of a User Mode Linux instance started by host/hil/bus.py (see there for the why).
# The root file system is the host's own (hostfs), so the run directory that bus.py prepared is
# visible here. The kernel passes unknown key=value boot parameters to init as environment, which
# is how `flexjoint_run=<dir>` arrives.
#
# Contract with bus.py:
#   $flexjoint_run/env.sh    sourced: exports the caller's environment, FLEXJOINT_CWD, FLEXJOINT_IFACE
#   $flexjoint_run/cmd.sh    the command, already shell-quoted
#   $flexjoint_run/status    written here: the command's exit status (or "setup <n>" on a setup failure)
#   console (con0)           the command's output between the lines "@@FLEXJOINT-BEGIN <token>" and
#                            "@@FLEXJOINT-END <token> <status>"; everything else is boot noise
# PID 1 must never exit (the kernel panics), so every path ends in a power-off.

PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin
export PATH
run="$flexjoint_run"
token="$flexjoint_token"

poweroff() {
    sync
    echo o > /proc/sysrq-trigger
    # sysrq power-off is asynchronous; PID 1 must still not exit meanwhile.
    while :; do sleep 60; done
}

fail_setup() {
    echo "flexjoint-uml: setup failed: $1" > /dev/console
    echo "setup $2" > "$run/status"
    poweroff
}

mount -t proc proc /proc || fail_setup "mount /proc" 10
mount -t sysfs sysfs /sys || fail_setup "mount /sys" 11
# A private /dev, /run and /dev/shm: the host's are not ours to write into, and Python's
# multiprocessing needs a working /dev/shm.
mount -t devtmpfs devtmpfs /dev 2>/dev/null || true
mkdir -p /dev/shm /dev/pts
mount -t tmpfs -o mode=1777 tmpfs /dev/shm || fail_setup "mount /dev/shm" 12
mount -t devpts devpts /dev/pts 2>/dev/null || true
mount -t tmpfs tmpfs /run || fail_setup "mount /run" 13
# No output post-processing on the console: the caller gets the command's bytes as they are.
stty -F /dev/console -opost 2>/dev/null || true

# First, so that even insmod runs with the caller's GLIBC_TUNABLES (see host/hil/bus.py on AVX in UML).
. "$run/env.sh" || fail_setup "source env.sh" 21

# Order matters: can-raw and can-dev need can; vcan needs can-dev.
mods=/lib/modules/$(uname -r)/kernel
[ -d "$mods" ] || mods=/usr/lib/uml/modules/$(uname -r)/kernel
for m in net/can/can.ko net/can/can-raw.ko drivers/net/can/dev/can-dev.ko drivers/net/can/vcan.ko; do
    insmod "$mods/$m" || fail_setup "insmod $mods/$m" 20
done
ip link set lo up 2>/dev/null || true

ip link add dev "$FLEXJOINT_IFACE" type vcan || fail_setup "ip link add $FLEXJOINT_IFACE" 22
ip link set up "$FLEXJOINT_IFACE" || fail_setup "ip link set up $FLEXJOINT_IFACE" 23
# the plant I/O link of the drives' boards (joint_fw --io-iface): a bus of its own
io="${FLEXJOINT_IO_IFACE:-vcan1}"
ip link add dev "$io" type vcan || fail_setup "ip link add $io" 22
ip link set up "$io" || fail_setup "ip link set up $io" 23
# bus.py's host_net: an Ethernet link to the host (a tap there), e.g. for a browser on a server here
if [ -n "$flexjoint_net" ]; then
    ip addr add "$flexjoint_net" dev eth0 || fail_setup "ip addr add $flexjoint_net dev eth0" 25
    ip link set eth0 up || fail_setup "ip link set eth0 up" 25
    for r in $(echo "${flexjoint_routes:-}" | tr ',' ' '); do
        ip route add "$r" dev eth0 || fail_setup "ip route add $r dev eth0" 25
    done
    FLEXJOINT_GUEST_ADDR="${flexjoint_net%/*}"
    export FLEXJOINT_GUEST_ADDR
fi
cd "$FLEXJOINT_CWD" || fail_setup "cd $FLEXJOINT_CWD" 24

echo "@@FLEXJOINT-BEGIN $token $(cut -d' ' -f1 /proc/uptime)" > /dev/console
sh "$run/cmd.sh" < /dev/null > /dev/console 2>&1
status=$?
echo "$status" > "$run/status"
echo "@@FLEXJOINT-END $token $status" > /dev/console
poweroff
