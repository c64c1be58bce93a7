"""`flexjoint drive ...`: the drives on a bus from the command line, on the drive API.

    flexjoint drive scan                          every drive: id, state, fault, parameter CRC, uptime
    flexjoint drive status 2                      one drive: its heartbeat, last EMCY, telemetry
    flexjoint drive params 2 get kp_nm_per_rad    (set NAME VALUE ..., dump [FILE], load FILE, store,
                                                   restore-defaults)
    flexjoint drive nmt 2 start                   (stop, reset, pre-op, clear-fault)
    flexjoint drive monitor                       a live table of the robot, refreshed in place
    flexjoint drive record out.log                every frame (candump -L, or --format mcap)
    flexjoint drive convert in.log out.mcap       a candump log as MCAP

The bus: --interface (python-can's: socketcan, virtual, udp_multicast, pcan, kvaser, slcan, ...) and
--channel (vcan0, can0, ...), or FLEXJOINT_INTERFACE / FLEXJOINT_CHANNEL. CAN FD is on (the DBC's
frames are CAN FD); --no-fd for an adapter that refuses it (then only NMT gets through)."""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
from can.interfaces.udp_multicast import UdpMulticastBus

from host.canbus.auth import AuthenticatedBus, HostAuth, Keyring
from host.canbus.errors import AuthError
from host.canbus import canlog, wire
from host.canbus.wire import DriverState, NmtCommand
from host.drive import params as P
from host.drive.api import CYCLIC_TYPES, STATUS_TYPES, DriveNetwork
from host.drive.errors import BusOpenError
from host.drive.mcap_log import convert
from host.paths import CAN_LOG

NMT_WORDS = {"start": NmtCommand.START, "stop": NmtCommand.STOP, "pre-op": NmtCommand.ENTER_PRE_OPERATIONAL,
             "reset": NmtCommand.RESET_NODE, "clear-fault": NmtCommand.RESET_FAULT}


def open_bus(interface: str, channel: str, fd: bool = True) -> can.BusABC:
    """A python-can bus; BusOpenError in one line when the interface or channel is not there."""
    kwargs: dict = {"interface": interface, "channel": channel, "fd": fd}
    if interface == "virtual":
        kwargs["receive_own_messages"] = False
    if interface == "udp_multicast" and channel.count(":") == 1 and "." in channel:
        group, port = channel.split(":")         # GROUP:PORT, IPv4 (two robots on one machine)
        if not port.isdigit() or not 0 < int(port) < 65536:
            raise BusOpenError(f"udp_multicast channel {channel!r}: the port must be 1..65535 (GROUP:PORT)")
        kwargs["channel"], kwargs["port"] = group, int(port)
    try:
        return can.Bus(**kwargs)
    except can.CanInterfaceNotImplementedError as e:
        raise BusOpenError(f"interface {interface!r}: {e} (python-can's interfaces: "
                           f"{', '.join(sorted(can.interfaces.VALID_INTERFACES))})") from None
    except (OSError, can.CanError, ValueError) as e:
        hint = ""
        if interface == "socketcan":
            hint = (f"; `ip link show {channel}` lists it if it exists. Without kernel CAN, run "
                    "`flexjoint sim` and use --interface udp_multicast (README \"Talk to a drive\")")
        raise BusOpenError(f"cannot open {interface} channel {channel!r}: {e}{hint}") from None


def node_id(text: str) -> int:
    """argparse type of a node id: 1..127, said in the usage error otherwise."""
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a node id (1..127)") from None
    if not wire.NODE_ID_MIN <= n <= wire.NODE_ID_MAX:
        raise argparse.ArgumentTypeError(f"{n} is not a node id ({wire.NODE_ID_MIN}..{wire.NODE_ID_MAX})")
    return n


def _bus_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--interface", default=os.environ.get("FLEXJOINT_INTERFACE", "socketcan"),
                   help="python-can interface (default: $FLEXJOINT_INTERFACE or %(default)s)")
    p.add_argument("--channel", default=os.environ.get("FLEXJOINT_CHANNEL", None),
                   help="the interface's channel (default: $FLEXJOINT_CHANNEL, or vcan0; udp_multicast: its group, "
                        "python-can's default group, or GROUP:PORT)")
    p.add_argument("--no-fd", dest="fd", action="store_false", help="classic CAN only")
    keys_arg(p)


def keys_arg(p: argparse.ArgumentParser) -> None:
    """--keys: the robot's keyring, for the drive tool and the dashboard alike."""
    p.add_argument("--keys", default=os.environ.get("FLEXJOINT_KEYS"), metavar="KEYRING",
                   help="an authenticated robot (firmware/dbc/README.md \"Authentication\"): the robot's keyring "
                        "(a TOML file: cycle_key and [drive_keys]); what is sent is sealed, what is received checked "
                        "(default: $FLEXJOINT_KEYS, or none: drives run --no-auth)")


def _channel(args) -> str:
    if args.channel:
        return args.channel
    if args.interface == "udp_multicast":
        return UdpMulticastBus.DEFAULT_GROUP_IPv4
    return "vcan0"


def with_keyring(bus: can.BusABC, keys_path: str | None) -> can.BusABC:
    """`bus` sealed and checked with the keyring at `keys_path` (--keys), as it is without one;
    BusOpenError (the bus shut) for a keyring that cannot be used."""
    if not keys_path:
        return bus
    try:
        return AuthenticatedBus(bus, HostAuth(Keyring.load(keys_path)))
    except AuthError as e:
        bus.shutdown()
        raise BusOpenError(str(e)) from None


def tool_bus(args) -> can.BusABC:
    """The tool's bus, sealed and checked with the keyring of --keys when given."""
    return with_keyring(open_bus(args.interface, _channel(args), args.fd), getattr(args, "keys", None))


def _network(args) -> DriveNetwork:
    return DriveNetwork(tool_bus(args), own_bus=True)


def cmd_scan(args) -> int:
    with _network(args) as net:
        t0 = time.monotonic()
        found = net.scan(window_s=args.window)
        dt = time.monotonic() - t0
    if not found:
        print(f"no drive answered on {args.interface} {_channel(args)} within {args.window:g} s "
              f"({net.frames_seen} frames seen)")
        return 1
    for i in found:
        print(i.line())
    print(f"{len(found)} drive(s) in {dt:.2f} s")
    return 0


def saturating(count: int, full: int = 0xFFFF) -> str:
    """A drive's 16-bit saturating counter as a person reads it: at its maximum it is a floor."""
    return f">={count}" if count >= full else str(count)


def cmd_status(args) -> int:
    with _network(args) as net:
        d = net.drive(args.node, timeout_s=args.timeout)
        s = net.stream((wire.Telemetry, wire.TelemetryStep), nodes=[args.node])
        i = d.heartbeat()
        tel = s.get(timeout_s=0.3).samples
        print(i.line())
        e = d.last_emcy()
        if e is not None:
            print(f"  last EMCY: {d.emcy_text(e)}")
        elif i.error_code:
            print(f"  last EMCY: none since this tool listened (sent when the fault latched); the fault's code "
                  f"from HEARTBEAT: {i.error_code} {i.error_name}")
        else:
            print("  last EMCY: none since this tool listened")
        if tel:
            m = tel[-1].msg
            print(f"  telemetry: omega {m.omega_est_rad_s:+.4f} rad/s, deadline misses {m.deadline_misses}, "
                  f"E2E errors {saturating(m.e2e_error_count)}, rx rejects {saturating(m.rx_reject_count)} (since START), "
                  f"step max {m.step_time_max_us} us")
        if i.state == DriverState.FAULT:
            print(f"  FAULT {i.error_code} {i.error_name}: `flexjoint drive nmt {args.node} clear-fault` clears it")
            return 3
    return 0


def cmd_params(args) -> int:
    with _network(args) as net:
        d = net.drive(args.node, timeout_s=args.timeout)
        if args.op == "get":
            for name in args.names or [p.name for p in P.PARAM_TABLE]:
                v = d.read(name)
                print(f"{v.spec.name} = {v.text()} {v.spec.unit}".rstrip())
        elif args.op == "set":
            if len(args.names) % 2 or not args.names:
                raise P.ParameterError("set takes NAME VALUE pairs, e.g. `set kp_nm_per_rad 300`")
            pairs = list(zip(args.names[::2], args.names[1::2]))
            for name, value in pairs:                         # every value checked before the first write
                P.to_micro(P.spec(name), value)
            for name, value in pairs:
                v = d.write(name, value)
                print(f"{v.spec.name} = {v.text()} {v.spec.unit}".rstrip())
        elif args.op == "dump":
            t0 = time.monotonic()
            values = d.dump()
            crc = d.check_crc()
            text = P.dump_text(values, f"flexjoint drive {args.node}: parameter block CRC-32 0x{crc:08X}\n"
                                       f"load with `flexjoint drive params N load FILE`")
            if args.file:
                Path(args.file).write_text(text)
                print(f"{len(values)} parameters of node {args.node} to {args.file} in {time.monotonic() - t0:.2f} s, "
                      f"CRC-32 0x{crc:08X}")
            else:
                sys.stdout.write(text)
        elif args.op == "load":
            if not args.file:
                raise P.ParameterError("load needs a FILE (what `dump FILE` wrote)")
            t0 = time.monotonic()
            written = d.load(args.file)
            crc = d.heartbeat().param_crc32
            print(f"{len(written)} parameters written to node {args.node} in {time.monotonic() - t0:.2f} s, "
                  f"block CRC-32 0x{crc:08X} (checked against HEARTBEAT)")
        elif args.op == "store":
            print(f"node {args.node}: stored, CRC-32 0x{d.store():08X}")
        elif args.op == "restore-defaults":
            print(f"node {args.node}: factory block held (volatile until store), CRC-32 0x{d.restore_defaults():08X}")
    return 0


def cmd_nmt(args) -> int:
    with _network(args) as net:
        d = net.drive(args.node, timeout_s=args.timeout)
        i = d.nmt(NMT_WORDS[args.command], timeout_s=args.timeout)
        print(i.line())
    return 0


def cmd_monitor(args) -> int:
    """A live table, one line per drive: state and fault, its cycle rate (from the cycle index each
    HEARTBEAT carries), the rates of the frames it sends, the last step telemetry. By default it
    listens to the drives' status frames only (10 Hz each): a monitor beside a running robot costs
    its host nothing measurable (README); --all receives and counts every frame (the 1 kHz ones too)."""
    listen = None if args.all else STATUS_TYPES
    with DriveNetwork(tool_bus(args), own_bus=True, listen=listen) as net:
        types = STATUS_TYPES if listen is not None else STATUS_TYPES + CYCLIC_TYPES
        s = net.stream(types=tuple(t for t in types if t is not wire.ParamResponse), maxlen=200_000)
        t_end = None if args.seconds is None else time.monotonic() + args.seconds
        counts: dict[tuple[int | None, str], int] = {}
        last: dict[tuple[int | None, str], object] = {}
        first_hb: dict[int, tuple[float, int]] = {}
        t0 = time.monotonic()
        missed = 0
        tty = sys.stdout.isatty()
        lines: list[str] = []
        try:
            while t_end is None or time.monotonic() < t_end:
                b = s.get(timeout_s=0.2)
                missed += b.missed
                for x in b.samples:
                    k = (x.node, x.msg.DBC_NAME)
                    counts[k] = counts.get(k, 0) + 1
                    last[k] = x
                    if isinstance(x.msg, wire.Heartbeat) and x.node not in first_hb:
                        first_hb[x.node] = (x.t_s, x.msg.hb_cycle_index)
                dt = max(time.monotonic() - t0, 1e-9)
                lines = [f"flexjoint drive monitor  {args.interface} {_channel(args)}  {dt:6.1f} s  "
                         f"frames {net.frames_seen}  missed {missed}"]
                for node in net.nodes_seen():
                    i = net.info(node)
                    hb = last.get((node, "HEARTBEAT"))
                    rate = "       -"
                    if hb is not None and node in first_hb and hb.t_s > first_hb[node][0]:
                        t_a, k_a = first_hb[node]
                        rate = f"{(hb.msg.hb_cycle_index - k_a) / (hb.t_s - t_a):8.1f}"
                    rates = " ".join(f"{name} {counts[(n, name)] / dt:.1f}/s" for (n, name) in sorted(counts, key=str)
                                     if n == node)
                    tm = last.get((node, "TELEMETRY_STEP")) or last.get((node, "TELEMETRY"))
                    tel = ""
                    if tm is not None:
                        m = tm.msg
                        tel = f"  omega {m.omega_est_rad_s:+8.3f} rad/s"
                        if isinstance(m, wire.TelemetryStep):
                            tel += f" tau_obs {m.tau_obs_nm:+8.2f} Nm torsion {m.torsion_est_deg:+.4f} deg"
                    fault = f"  FAULT {i.error_code} {i.error_name}" if i.error_code else ""
                    lines.append(f"  node {node:3d} {i.state.name:<15} k {i.cycle_index:>9d} {rate} cycles/s{tel}"
                                 f"  [{rates}]{fault}")
                if tty:
                    sys.stdout.write("\x1b[H\x1b[J" + "\n".join(lines) + "\n")
                    sys.stdout.flush()
        except KeyboardInterrupt:
            print(f"monitor stopped (Ctrl-C) after {time.monotonic() - t0:.1f} s")
        if not tty:
            print("\n".join(lines))
    return 0


def _record_python_can(bus: can.BusABC, out: Path, fmt: str, seconds: float | None) -> int:
    """Record with python-can's reader (any interface); the frames in memory until the end."""
    frames: list[tuple[float, int, bytes, bool]] = []

    failed: list[BaseException] = []

    class _Raw(can.Listener):
        def on_message_received(self, m: can.Message) -> None:
            if not (m.is_error_frame or m.is_remote_frame or m.is_extended_id):
                frames.append((m.timestamp, m.arbitration_id, bytes(m.data), m.is_fd))

        def on_error(self, exc: Exception) -> None:
            failed.append(exc)             # the reader stops: the recording ends here, and says so

    notifier = can.Notifier(bus, [_Raw()], timeout=0.05)
    t_end = None if seconds is None else time.monotonic() + seconds
    stopped = "time"
    try:
        while (t_end is None or time.monotonic() < t_end) and not failed:
            time.sleep(0.05)
    except KeyboardInterrupt:
        stopped = "Ctrl-C"           # the normal end of an open-ended recording: the file is written below
    finally:
        notifier.stop(timeout=1.0)
        bus.shutdown()
    _write(out, fmt, list(frames))
    if failed:
        raise BusOpenError(f"the bus failed during the recording ({failed[0]}): {len(frames)} frames up to it "
                           f"written to {out}")
    print(f"recording stopped by {stopped}")
    return len(frames)


def _write(out: Path, fmt: str, frames) -> None:
    if fmt == "mcap":
        convert(out, out, frames=frames)
    else:
        canlog.write_log(out, frames)


def cmd_record(args) -> int:
    """Every frame: on socketcan the port's C logger (one recvmmsg per wake-up, an 8 MiB buffer:
    none lost at the robot's rate), elsewhere python-can's reader. Ctrl-C ends it, the file closed
    and readable."""
    out = Path(args.out)
    fmt = args.format or ("mcap" if out.suffix == ".mcap" else "candump")
    channel = _channel(args)
    t0 = time.monotonic()
    if args.interface == "socketcan" and CAN_LOG.exists():
        if not Path(f"/sys/class/net/{channel}").exists():
            raise BusOpenError(f"cannot open socketcan channel {channel!r}: no such interface "
                               f"(`ip link show {channel}`)")
        raw = out if fmt == "candump" else out.with_name(out.name + ".candump")
        with open(raw, "wb") as f:
            p = subprocess.Popen([str(CAN_LOG), "--iface", channel, "--rcvbuf", str(8 << 20)], stdout=f,
                                 stderr=subprocess.PIPE, start_new_session=True)
            stopped = "the logger's exit"
            try:
                if args.seconds is None:
                    p.wait()
                else:
                    p.wait(timeout=args.seconds)
            except subprocess.TimeoutExpired:
                stopped = "time"             # --seconds elapsed: the logger is stopped below
            except KeyboardInterrupt:
                stopped = "Ctrl-C"           # the logger (its own session) is stopped below, the file kept
            finally:
                if p.poll() is None:
                    p.send_signal(signal.SIGINT)
                    try:
                        p.wait(timeout=2.0)
                    except subprocess.TimeoutExpired:
                        p.kill()
                        p.wait()
            err = p.stderr.read().decode(errors="replace").strip() if p.stderr else ""
        if p.returncode not in (0, -signal.SIGINT, 130) and stopped != "Ctrl-C":
            raise BusOpenError(f"the C logger failed (exit {p.returncode}): {err or 'no message'}; "
                               f"what it wrote is in {raw}")
        frames = canlog.read_log(raw)
        if fmt == "mcap":
            stats = convert(raw, out, frames=frames)
            raw.unlink()
            print(f"{stats.frames} frames ({stats.decoded} decoded, {stats.channels} channels) to {out} "
                  f"in {time.monotonic() - t0:.1f} s")
        else:
            print(f"{len(frames)} frames to {out} in {time.monotonic() - t0:.1f} s")
        print(f"  recording stopped by {stopped}")
        if err:
            print(f"  can_log: {err.splitlines()[-1]}")
        return 0
    n = _record_python_can(open_bus(args.interface, channel, args.fd), out, fmt, args.seconds)
    print(f"{n} frames to {out} ({fmt}) in {time.monotonic() - t0:.1f} s")
    return 0


def cmd_convert(args) -> int:
    src, out = Path(args.log), Path(args.out)
    if not src.exists():
        raise BusOpenError(f"{src}: no such file")
    stats = convert(src, out)
    print(f"{stats.frames} frames of {src} to {out}: {stats.decoded} decoded into {stats.channels} channels, "
          f"{stats.undecoded} not in the DBC")
    return 0


def add_parser(sub) -> None:
    d = sub.add_parser("drive", help="the drives on a CAN bus: scan, status, parameters, NMT, monitor, record",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ds = d.add_subparsers(dest="drive_cmd", required=True)

    p = ds.add_parser("scan", help="every drive on the bus from its heartbeats")
    _bus_args(p)
    p.add_argument("--window", type=float, default=0.35, help="how long to listen, s (default: %(default)s)")
    p.set_defaults(fn=cmd_scan)

    p = ds.add_parser("status", help="one drive: state, fault by name, last EMCY, telemetry")
    p.add_argument("node", type=node_id)
    _bus_args(p)
    p.add_argument("--timeout", type=float, default=1.0, help="s to wait for its heartbeat (default: %(default)s)")
    p.set_defaults(fn=cmd_status)

    p = ds.add_parser("params", help="a drive's parameters by name: get, set, dump, load, store, restore-defaults",
                      description="get [NAME ...] | set NAME VALUE [NAME VALUE ...] | dump [FILE.toml] | "
                                  "load FILE.toml | store | restore-defaults. Values in the units the table states "
                                  "(`dump` lists every parameter with its unit and range).")
    p.add_argument("node", type=node_id)
    p.add_argument("op", choices=("get", "set", "dump", "load", "store", "restore-defaults"))
    p.add_argument("names", nargs="*", help="get: names; set: NAME VALUE pairs; dump/load: the file")
    _bus_args(p)
    p.add_argument("--timeout", type=float, default=1.0, help="s to wait for its heartbeat (default: %(default)s)")
    p.set_defaults(fn=lambda a: cmd_params(_file_arg(a)))

    p = ds.add_parser("nmt", help="a state change: start, stop, pre-op, reset, clear-fault")
    p.add_argument("node", type=node_id)
    p.add_argument("command", choices=tuple(NMT_WORDS))
    _bus_args(p)
    p.add_argument("--timeout", type=float, default=2.0, help="s to wait for the new state (default: %(default)s)")
    p.set_defaults(fn=cmd_nmt)

    p = ds.add_parser("monitor", help="a live table of the robot's drives, refreshed in place")
    _bus_args(p)
    p.add_argument("--seconds", type=float, default=None, help="stop after S seconds (default: until Ctrl-C)")
    p.add_argument("--all", action="store_true",
                   help="receive every frame (CYCLE, TORQUE_SLIM at 1 kHz too) and count its rate; default: the "
                        "drives' status frames only, which costs a running robot's host nothing")
    p.set_defaults(fn=cmd_monitor)

    p = ds.add_parser("record", help="every frame of the bus to a file (candump -L, or MCAP)")
    p.add_argument("out", help="the file (.mcap: MCAP)")
    p.add_argument("--format", choices=("candump", "mcap"), default=None, help="default: from the file's suffix")
    _bus_args(p)
    p.add_argument("--seconds", type=float, default=None, help="stop after S seconds (default: until Ctrl-C)")
    p.set_defaults(fn=cmd_record)

    p = ds.add_parser("convert", help="a candump -L log to MCAP (one channel per CAN id, decoded by the DBC)")
    p.add_argument("log")
    p.add_argument("out")
    p.set_defaults(fn=cmd_convert)


def _file_arg(a):
    a.file = a.names[0] if a.op in ("dump", "load") and a.names else None
    return a


__all__ = ["add_parser", "open_bus"]
