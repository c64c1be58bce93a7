"""Fault injection on the HIL path (issue 5 item 7): short runs of joint_fw processes and the plant
on the bus with frames dropped, held back, duplicated or corrupted in the plant's sender, a driver
killed, the bus flooded by can-utils' cangen, the SYNC or the whole plant stream stopped, and the
rig itself killed. Writes `OUT/faults.json` and prints a table.

    python -m host.hil.bus -- python -m host.hil.faults --out out/hil      # on the bus (UML here)
    python -m host.hil.faults --list                                   # the cases, nothing run
    python -m host.hil.faults --out out/hil --case drop_burst3 --case flood_random

Per case, faults.json holds what was injected (kind, rate/count, which frames), what each driver
did (heartbeat state transitions with error codes, EMCY codes, its last TELEMETRY counters, its
exit line), the time to safe state in control periods, and the frames lost (sent by the plant,
logged by candump, received). Everything is read from the candump log of the case, so it is what
the bus saw, not what a process believes.

Time to safe state: from `trip_k`, the period of the first injected fault that must trip (stated
per case), to the first TORQUE of the node with torque 0 after its EMCY, counted in control
periods by the cycle index in the frames (lockstep: deterministic). Where no TORQUE follows
(a stopped SYNC in lockstep: the driver steps only on SYNC) it is the wall time from the last
valid SYNC to the EMCY divided by Ts ("wall"); in paced mode it is the number of TORQUE frames the
driver sent (its own clock's periods) between the last ENCODER and the EMCY.

The l2_ cases run on the robot's bus as `make hil` does: layout 2 (one CYCLE per group of 3
joints: the group's SYNC and references) with the encoders on the drives' boards over the plant
I/O link (vcan1). There a drive does not step on, nor answer, a CYCLE that trips it: where no
TORQUE_SLIM follows the EMCY and the lockstep run stopped, the time to safe state is the period it
stopped in (the drive's board got torque 0 at the transition). Under availability a burst's
first CYCLE after the gap is the loss's candidate, not stepped on: the lockstep master's wait for
its answer stops the run naming the group ("group_stops"; a paced master's next CYCLE confirms the
loss, 320: l2_cycle_burst2_avail_paced).

Errors are exceptions (RigError); only main() turns them into an exit status: 0 when every case
showed its safety property, 1 otherwise (faults.json is written in both cases).
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import select
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from host.canbus import canlog, wire
from host.canbus.transport import RawCanBus
from host.errors import FlexjointError, RigError
from host.hil import bus
from host.hil.faults.injectors import Injector, Random, StopStreams, Targeted
from host.hil.io_link import SocketIoLink
from host.hil.master import BusMaster
from host.hil.procs import ProcessGroup
from host.hil.rig import run_inside, start_drivers, start_logger, stop_logger
from host.hil.session import NODES, HilRunFailed, RigSession, quantized_setpoints
from host.paths import REPO
from host.loop.closed_loop import setpoints_for
from host.loop.runs import feedforward_for, load_setup
from sim_plant.plant import Plant

CASE_CONFIG = "II.FF+PD+VS"
CASE_CYCLES = 1000              # 1 s of the Fig. 6 trajectory per case
IO_IFACE = "vcan1"             # the plant I/O link inside the bus (host/hil/uml/init.sh)
PROCESS_NAMES = ("joint_fw", "can_log", "candump", "cangen")
E2E_FAULTS = (320, 321)
# the e2e_policy parameter (firmware/dbc/README.md "Protocol"): 0 safety-first, 1 availability
SAFETY_FIRST = {"e2e_policy": 0}
AVAILABILITY = {"e2e_policy": 1}
FLOOD_RANDOM = ["-I", "r", "-L", "r", "-D", "r", "-m", "-g", "0", "-i"]
# a burst of 500 junk frames at full rate: what the bus still carries beside the genuine SYNC
# (a babbler at the stream's own rate interleaves with it and rarely sends two in a row, so
# safety-first would trip only by chance: not a case with one outcome)
FLOOD_SYNC = ["-I", "080", "-L", "8", "-f", "-D", "r", "-g", "0", "-n", "500", "-i"]
# at full rate: on vcan inside UML the drivers then drain junk faster than anything else and the
# genuine stream starves, as it would on a real bus where 0x080 wins every arbitration
FLOOD_SYNC_FULL = ["-I", "080", "-L", "8", "-f", "-D", "r", "-g", "0", "-i"]
ABSENCE_FAULTS = (310, 311, 312)
# The junk-beside-a-valid-stream cases run with the SYNC watchdog at its 10 s maximum: cangen at full
# rate loads the UML guest, and a stall of the plant's SYNC beyond the default 1 s (measured: a 310
# in loaded `make test` runs, never in the module alone) is not what they test; the watchdog has its
# own cases (sync_stop_*), and the full-rate SYNC floods keep the default (their absence fault is
# part of what they show)
JUNK_WD = {"wd_sync_timeout_periods": 10000}
TS_S = 1e-3


# ---------------------------------------------------------------------------------------------
# the cases

@dataclass
class Case:
    name: str
    what: str
    mode: str = "lockstep"
    cycles: int = CASE_CYCLES
    injector: Callable[[], Injector] = Injector
    limits: dict = field(default_factory=dict)        # watchdog/limit overrides for this case
    cangen: list[str] | None = None                   # cangen arguments after the interface
    cangen_at: int = 0                                # period at which cangen starts
    kill_node_at: tuple[int, int] | None = None       # (node, period): SIGKILL that driver
    trip_k: int | None = None                         # first injected fault that must trip
    expect: str = "no_fault"                          # no_fault | no_fault_rejects | fault | group_stops | rig_failed | no_orphans | survive
    fault_nodes: tuple[int, ...] = ()
    fault_codes: tuple[int, ...] = ()
    safe_within: int | None = None                    # stated bound on the time to safe state, periods
    nominal_periods: int | None = None                # wall-time/own-clock cases: the watchdog's timeout
    io: bool = False                                  # the encoders on the drives' boards, over the plant I/O link
    io_drop: Callable[[int, int], bool] | None = None # (node, k): that count lost on the I/O link
    layout: str = "per_joint"                         # the cyclic wire: per_joint (layout 1) or grouped (layout 2)

    @property
    def grouped(self) -> bool:
        return self.layout == "grouped"


def cases() -> list[Case]:
    base = [
        Case("baseline", "no injection: 1 s of the trajectory in lockstep"),
        Case("drop_1pct", "1 % of the cyclic frames dropped, isolated single losses",
             injector=lambda: Random("drop", 0.01)),
        # the default policy (availability): the first frame after the gap (303) is the loss's
        # candidate, the next one (304) confirms it; under safety-first 303 trips
        Case("drop_burst3", "3 ENCODER frames of node 1 in a row dropped (periods 300-302)",
             injector=lambda: Targeted("drop", "ENCODER", 1, [300, 301, 302]), trip_k=301,
             expect="fault", fault_nodes=(1,), fault_codes=(320,), safe_within=3),
        # a genuine two-frame loss faults within 2 periods under either policy (the safety figure)
        Case("drop_burst2_safety", "safety-first: 2 ENCODER frames of node 1 in a row dropped (300-301)",
             injector=lambda: Targeted("drop", "ENCODER", 1, [300, 301]), trip_k=301, limits=SAFETY_FIRST,
             expect="fault", fault_nodes=(1,), fault_codes=(320,), safe_within=2),
        Case("drop_burst2_avail", "availability: 2 ENCODER frames of node 1 in a row dropped (300-301)",
             injector=lambda: Targeted("drop", "ENCODER", 1, [300, 301]), trip_k=301, limits=AVAILABILITY,
             expect="fault", fault_nodes=(1,), fault_codes=(320,), safe_within=2),
        Case("delay_late_1pct", "1 % of ENCODER/SETPOINT frames held back until after their SYNC",
             injector=lambda: Random("late", 0.01)),
        Case("delay_reorder", "safety-first: ENCODER of node 1, period 300, held back one period (arrives after "
                              "301's: stale)",
             injector=lambda: Targeted("reorder", "ENCODER", 1, [300]), trip_k=300, limits=SAFETY_FIRST,
             expect="fault", fault_nodes=(1,), fault_codes=(320,), safe_within=1),
        Case("dup_1pct", "1 % of the cyclic frames sent twice",
             injector=lambda: Random("dup", 0.01)),
        Case("dup_burst", "safety-first: ENCODER of node 1, period 300, sent 3 times (2 repeats in a row)",
             injector=lambda: Targeted("dup", "ENCODER", 1, [300], copies=3), trip_k=300, limits=SAFETY_FIRST,
             expect="fault", fault_nodes=(1,), fault_codes=(320,), safe_within=0),
        Case("dup_burst_avail", "availability: ENCODER of node 1, period 300, sent 3 times: the repeats are "
                                "discarded, the stream goes on",
             injector=lambda: Targeted("dup", "ENCODER", 1, [300], copies=3), limits=AVAILABILITY,
             expect="no_fault_rejects"),
        Case("corrupt_1pct", "one bit flipped in 1 % of the cyclic frames, isolated",
             injector=lambda: Random("corrupt", 0.01)),
        Case("corrupt_burst2", "safety-first: one bit flipped in ENCODER of node 1 in periods 300 and 301",
             injector=lambda: Targeted("corrupt", "ENCODER", 1, [300, 301]), trip_k=301, limits=SAFETY_FIRST,
             expect="fault", fault_nodes=(1,), fault_codes=(321,), safe_within=0),
        # the corrupted frames are frames of the stream lost: the loss faults when the stream confirms it
        Case("corrupt_burst2_avail", "availability: one bit flipped in ENCODER of node 1 in periods 300 and 301",
             injector=lambda: Targeted("corrupt", "ENCODER", 1, [300, 301]), trip_k=301, limits=AVAILABILITY,
             expect="fault", fault_nodes=(1,), fault_codes=(320,), safe_within=2),
        # 300 periods of wall time: short enough for a short case, long enough that a loaded UML
        # does not trip it before the SYNC stops (100 did, once, in a parallel test run)
        Case("stop_sync", "safety-first: SYNC stops at period 300 (ENCODER/SETPOINT go on at 1 kHz); "
                          "wd_sync_timeout_periods = 300 for this case",
             cycles=900, injector=lambda: StopStreams(300, ["SYNC"]), limits={"wd_sync_timeout_periods": 300, **SAFETY_FIRST},
             trip_k=300, expect="fault", fault_nodes=(1, 2), fault_codes=(310,), nominal_periods=300),
        # availability: inputs running ahead of a stopped SYNC leave the cycle window; they are not
        # committed, so the input streams show a loss the next frames confirm: 320 within a few
        # periods, before the SYNC watchdog (safe, sooner; the code names the input stream)
        Case("stop_sync_avail", "availability: SYNC stops at period 300 (ENCODER/SETPOINT go on at 1 kHz)",
             cycles=900, injector=lambda: StopStreams(300, ["SYNC"]), limits={"wd_sync_timeout_periods": 300, **AVAILABILITY},
             trip_k=300, expect="fault", fault_nodes=(1, 2), fault_codes=(310, 320)),
        # vel_max at its field limit: inside a loaded UML a paced run can stall long enough for the
        # velocity limit to trip first (330/331, safe too, but not what this case is about)
        Case("plant_stop", "paced: the plant stops sending at period 500 (process alive); "
                           "vel_max_rad_s = 500 for this case",
             mode="paced", injector=lambda: StopStreams(500, ["ENCODER", "SETPOINT"]), trip_k=500,
             limits={"vel_max_rad_s": 500},
             expect="fault", fault_nodes=(1, 2), fault_codes=(311,), nominal_periods=50),
        # the robot's bus as a robot has it: each drive reads its encoder on its board (vcan1)
        Case("io_baseline", "the encoders on the drives' boards over the plant I/O link (vcan1): no count on "
                            "the control bus", io=True),
        # a lost I/O link is a lost encoder: node 1's watchdog (wd_encoder_timeout_periods, 10) trips
        # 311 after 10 periods without a count, node 2 runs on; as a stopped ENCODER stream
        Case("io_link_lost", "the plant I/O link of node 1 silent from period 300 (node 2's goes on)",
             io=True, io_drop=lambda node, k: node == 1 and k >= 300, trip_k=300,
             expect="fault", fault_nodes=(1,), fault_codes=(311,), safe_within=11),
        Case("kill_driver", "joint_fw node 2 SIGKILLed at period 500 (the rig's own run path)",
             kill_node_at=(2, 500), expect="rig_failed"),
        Case("kill_driver_paced", "paced: joint_fw node 2 SIGKILLed at period 500 (the rig's own run path)",
             mode="paced", kill_node_at=(2, 500), expect="rig_failed"),
        # the independent client's flood: random ids, lengths, data and frame types at full rate
        Case("flood_random_safety", "safety-first: cangen -I r -L r -D r -m -g 0 -i during the whole run",
             cangen=FLOOD_RANDOM, limits={**SAFETY_FIRST, **JUNK_WD}, expect="survive"),
        Case("flood_random_avail", "availability: cangen -I r -L r -D r -m -g 0 -i during the whole run",
             cangen=FLOOD_RANDOM, limits={**AVAILABILITY, **JUNK_WD}, expect="no_fault_rejects"),
        # the broadcast SYNC id alone, random 8-byte FD payloads beside the genuine SYNC
        Case("flood_sync_safety", "safety-first: cangen on the SYNC id 0x080 (500 random 8-byte FD frames, "
                                  "-g 0) at period 300",
             cangen=FLOOD_SYNC, cangen_at=300, trip_k=300, limits={**SAFETY_FIRST, **JUNK_WD},
             expect="fault", fault_nodes=(1, 2), fault_codes=E2E_FAULTS),
        Case("flood_sync_avail", "availability: cangen on the SYNC id 0x080 (500 random 8-byte FD frames, "
                                 "-g 0) at period 300",
             cangen=FLOOD_SYNC, cangen_at=300, limits={**AVAILABILITY, **JUNK_WD}, expect="no_fault_rejects"),
        # full rate: no policy keeps a starved stream alive; under availability the junk itself
        # never faults a joint, the absence of the genuine stream does (watchdog), torque 0
        Case("flood_sync_full_avail", "availability: cangen on the SYNC id 0x080 at full rate (-g 0) from "
                                      "period 300 on",
             cangen=FLOOD_SYNC_FULL, cangen_at=300, limits=AVAILABILITY, expect="survive",
             fault_codes=ABSENCE_FAULTS + (320,)),
        Case("flood_sync_full_safety", "safety-first: cangen on the SYNC id 0x080 at full rate (-g 0) from "
                                       "period 300 on",
             cangen=FLOOD_SYNC_FULL, cangen_at=300, limits=SAFETY_FIRST, expect="survive",
             fault_codes=E2E_FAULTS + ABSENCE_FAULTS),
        Case("flood_targeted", "safety-first: cangen on node 1's ENCODER id 0x181 (100 random 8-byte FD frames, "
                               "-g 0) at period 300",
             cangen=["-I", "181", "-L", "8", "-f", "-D", "r", "-g", "0", "-n", "100", "-i"], cangen_at=300,
             trip_k=300, limits={**SAFETY_FIRST, **JUNK_WD}, expect="fault", fault_nodes=(1,), fault_codes=E2E_FAULTS),
        Case("flood_targeted_avail", "availability: cangen on node 1's ENCODER id 0x181 (100 random 8-byte FD "
                                     "frames, -g 0) at period 300",
             cangen=["-I", "181", "-L", "8", "-f", "-D", "r", "-g", "0", "-n", "100", "-i"], cangen_at=300,
             limits={**AVAILABILITY, **JUNK_WD}, expect="no_fault_rejects"),
        Case("kill_rig", "the rig's process (plant, ProcessGroup) SIGKILLed mid-run: its children must go",
             expect="no_orphans"),
    ]
    return base + robot_bus_cases({c.name: c for c in base})


def _l2(name: str, what: str, **kw) -> Case:
    """A case on the robot's bus as `make hil` runs it: layout 2 (one CYCLE per group of 3 joints,
    the SYNC and the references of both drives here), the encoders on the drives' boards over the
    plant I/O link."""
    return Case("l2_" + name, "layout 2 + I/O link: " + what, io=True, layout="grouped", **kw)


def robot_bus_cases(layout1: dict[str, Case]) -> list[Case]:
    """Today's cases that apply to the robot's bus, and its own. Not here: the ENCODER-stream
    cases (no count travels on this bus; a lost count on the board's link is io_link_lost's
    watchdog case), delay_late (no frame of a period goes before its CYCLE: the CYCLE is the
    period's one downstream frame), the flood of one node's ENCODER id (no such stream: the CYCLE
    floods cover the downstream id), kill_rig (the rig's own processes, whatever the layout)."""
    cyc = lambda action, ks, **kw: (lambda: Targeted(action, "CYCLE", 1, ks, **kw))   # group 1: nodes 1, 2
    flood_cycle = ["-I", "401", "-L", "48", "-f", "-D", "r", "-g", "0"]

    def same(name: str) -> Case:
        """Layout 1's case as it is, on the robot's bus."""
        c = layout1[name]
        return dataclasses.replace(c, name="l2_" + name, what="layout 2 + I/O link: " + c.what, io=True, layout="grouped")

    return [
        _l2("baseline", "no injection: 1 s of the trajectory in lockstep"),
        _l2("drop_1pct", "1 % of the CYCLE frames dropped, isolated single losses",
            injector=lambda: Random("drop", 0.01)),
        # a lost CYCLE is a lost SYNC of its group: no step, the plant holds the power stages' torque
        _l2("cycle_lost_safety", "safety-first: the CYCLE of period 300 dropped: bridged",
            injector=cyc("drop", [300]), limits=SAFETY_FIRST),
        _l2("cycle_lost_avail", "availability: the CYCLE of period 300 dropped: bridged",
            injector=cyc("drop", [300]), limits=AVAILABILITY),
        # a burst faults the group, both of its drives. Safety-first: the first CYCLE after the gap
        # trips 320 (the drive does not step on it: its torque 0 goes to the board at the EMCY).
        # Availability: that CYCLE is the loss's candidate, not stepped on, and in lockstep the
        # master waits for its TORQUE_SLIM in vain: the run stops naming both nodes (simulated
        # time stands still, the plant integrates no further period) and the drives trip the SYNC
        # watchdog, 310, with torque 0. A robot's paced master sends the next CYCLE, which
        # confirms the loss: 320 (the _paced case).
        _l2("cycle_burst3", "3 CYCLEs in a row dropped (periods 300-302): the run stops at the candidate, "
                            "the group faults",
            injector=cyc("drop", [300, 301, 302]), expect="group_stops", fault_nodes=(1, 2), fault_codes=(310,)),
        _l2("cycle_burst2_safety", "safety-first: 2 CYCLEs in a row dropped (300-301): the group faults",
            injector=cyc("drop", [300, 301]), trip_k=301, limits=SAFETY_FIRST,
            expect="fault", fault_nodes=(1, 2), fault_codes=(320,), safe_within=1),   # 302 trips: the run stops
        _l2("cycle_burst2_avail", "availability: 2 CYCLEs in a row dropped (300-301): the run stops at the "
                                  "candidate, the group faults",
            injector=cyc("drop", [300, 301]), limits=AVAILABILITY,
            expect="group_stops", fault_nodes=(1, 2), fault_codes=(310,)),
        _l2("cycle_burst2_avail_paced", "paced, availability: 2 CYCLEs in a row dropped (300-301): the next "
                                        "confirms the loss, the group faults",
            mode="paced", injector=cyc("drop", [300, 301]), trip_k=301, limits=AVAILABILITY,
            expect="fault", fault_nodes=(1, 2), fault_codes=(320,)),
        # 301's CYCLE is stepped on (one lost: bridged), the stale 300 behind it trips: the first
        # torque-0 answer is 302's (layout 1: 1, the stale ENCODER trips before its SYNC)
        _l2("delay_reorder", "safety-first: the CYCLE of period 300 held back one period (arrives after 301's: "
                             "stale)", injector=cyc("reorder", [300]), trip_k=300, limits=SAFETY_FIRST,
            expect="fault", fault_nodes=(1, 2), fault_codes=(320,), safe_within=2),
        _l2("dup_1pct", "1 % of the CYCLE frames sent twice", injector=lambda: Random("dup", 0.01)),
        # the repeats follow the CYCLE stepped on: the second one trips, and the first torque-0
        # answer is 301's (layout 1: 0, the repeats come before their SYNC)
        _l2("dup_burst", "safety-first: the CYCLE of period 300 sent 3 times (2 repeats in a row)",
            injector=cyc("dup", [300], copies=3), trip_k=300, limits=SAFETY_FIRST,
            expect="fault", fault_nodes=(1, 2), fault_codes=(320,), safe_within=1),
        _l2("dup_burst_avail", "availability: the CYCLE of period 300 sent 3 times: the repeats are discarded",
            injector=cyc("dup", [300], copies=3), limits=AVAILABILITY, expect="no_fault_rejects"),
        _l2("corrupt_1pct", "one bit flipped in 1 % of the CYCLE frames, isolated",
            injector=lambda: Random("corrupt", 0.01)),
        # the second corrupted CYCLE trips and is no step: the first torque-0 answer is 302's
        _l2("corrupt_burst2", "safety-first: one bit flipped in the CYCLE of periods 300 and 301",
            injector=cyc("corrupt", [300, 301]), trip_k=301, limits=SAFETY_FIRST,
            expect="fault", fault_nodes=(1, 2), fault_codes=(321,), safe_within=1),
        # corrupted = lost: as cycle_burst2_avail
        _l2("corrupt_burst2_avail", "availability: one bit flipped in the CYCLE of periods 300 and 301: the run "
                                    "stops at the candidate, the group faults",
            injector=cyc("corrupt", [300, 301]), limits=AVAILABILITY,
            expect="group_stops", fault_nodes=(1, 2), fault_codes=(310,)),
        # a stopped CYCLE is a stopped SYNC; no input stream runs ahead of it on this bus (the
        # counts are on the boards), so the SYNC watchdog trips under either policy
        _l2("stop_cycle_safety", "safety-first: the CYCLE stops at period 300 (the I/O link goes on); "
                                 "wd_sync_timeout_periods = 300",
            cycles=900, injector=lambda: StopStreams(300, ["CYCLE"]),
            limits={"wd_sync_timeout_periods": 300, **SAFETY_FIRST},
            trip_k=300, expect="fault", fault_nodes=(1, 2), fault_codes=(310,), nominal_periods=300),
        _l2("stop_cycle_avail", "availability: the CYCLE stops at period 300 (the I/O link goes on); "
                                "wd_sync_timeout_periods = 300",
            cycles=900, injector=lambda: StopStreams(300, ["CYCLE"]),
            limits={"wd_sync_timeout_periods": 300, **AVAILABILITY},
            trip_k=300, expect="fault", fault_nodes=(1, 2), fault_codes=(310,), nominal_periods=300),
        _l2("plant_stop", "paced: the master's CYCLE and the plant's I/O link stop at period 500 (processes "
                          "alive); vel_max_rad_s = 500",
            mode="paced", injector=lambda: StopStreams(500, ["CYCLE"]), io_drop=lambda node, k: k >= 500,
            trip_k=500, limits={"vel_max_rad_s": 500},
            expect="fault", fault_nodes=(1, 2), fault_codes=(311, 312), nominal_periods=50),
        *(same(n) for n in ("io_link_lost", "kill_driver", "kill_driver_paced", "flood_random_safety",
                            "flood_random_avail")),
        _l2("flood_cycle_safety", "safety-first: cangen on group 1's CYCLE id 0x401 (500 random 48-byte FD "
                                  "frames, -g 0) at period 300",
            cangen=flood_cycle + ["-n", "500", "-i"], cangen_at=300, trip_k=300,
            limits={**SAFETY_FIRST, **JUNK_WD}, expect="fault", fault_nodes=(1, 2), fault_codes=E2E_FAULTS),
        _l2("flood_cycle_avail", "availability: cangen on group 1's CYCLE id 0x401 (500 random 48-byte FD "
                                 "frames, -g 0) at period 300",
            cangen=flood_cycle + ["-n", "500", "-i"], cangen_at=300,
            limits={**AVAILABILITY, **JUNK_WD}, expect="no_fault_rejects"),
        _l2("flood_cycle_full_avail", "availability: cangen on the CYCLE id 0x401 at full rate (-g 0) from "
                                      "period 300 on",
            cangen=flood_cycle + ["-i"], cangen_at=300, limits=AVAILABILITY, expect="survive",
            fault_codes=ABSENCE_FAULTS + (320,)),
        _l2("flood_cycle_full_safety", "safety-first: cangen on the CYCLE id 0x401 at full rate (-g 0) from "
                                       "period 300 on",
            cangen=flood_cycle + ["-i"], cangen_at=300, limits=SAFETY_FIRST, expect="survive",
            fault_codes=E2E_FAULTS + ABSENCE_FAULTS),
    ]


_STATE = {int(s): s.name for s in wire.DriverState}


def driver_view(frames, node: int, grouped: bool = False) -> dict:
    """What the bus shows of one driver: state transitions, EMCY, TORQUE, last TELEMETRY.
    `torques`: (log index, time, k mod 2^16 of the step, tau raw). Layout 2's TORQUE_SLIM carries
    k mod 2 only: its step is the newest CYCLE of the node's group in the log that has that
    parity (lockstep: the master sends CYCLE(k+1) only after every TORQUE_SLIM(k); a stale CYCLE
    held back and sent later does not move the newest)."""
    hb_id, em_id = wire.can_id(wire.Heartbeat, node), wire.can_id(wire.Emcy, node)
    tq_name, tm_name = ("TORQUE_SLIM", "TELEMETRY_STEP") if grouped else ("TORQUE", "TELEMETRY")
    tq_id = wire.can_id(wire.TorqueSlim if grouped else wire.Torque, node)
    tm_id = wire.can_id(wire.TelemetryStep if grouped else wire.Telemetry, node)
    cyc_id = wire.step_trigger_id(node, True) if grouped else None
    i_cyc_k = wire.layout("CYCLE").signals.index("cycle_index")
    i_tq_k, i_tq_tau = (wire.layout(tq_name).signals.index(x) for x in ("cycle_index_lo", "tau_cmd_nm"))
    k_newest = None
    transitions, emcy, torques, telemetry = [], [], [], None
    rejected = 0
    last = None
    for i, (t, cid, d, fd) in enumerate(frames):
        try:
            if cid == cyc_id:
                k = wire.unpack_raw("CYCLE", d, cid)[i_cyc_k]   # CRC checked: a flood's is not the master's
                # ... but one random frame in 256 passes a CRC-8: the master's index moves by one
                # per period (a few more past frames lost or corrupted), not by thousands
                if k_newest is None or k_newest < k <= k_newest + 8:
                    k_newest = k
                continue
            # HEARTBEAT and EMCY carry the E2E header: decode checks the CRC, a flood's frame on
            # the driver's id is not the driver's
            if cid == hb_id:
                _, m = wire.decode(cid, d)
                cur = (int(m.hb_state), int(m.hb_error_code))
                if cur != last:
                    transitions.append({"t": t, "state": _STATE.get(cur[0], str(cur[0])), "error_code": cur[1]})
                    last = cur
            elif cid == em_id:
                _, m = wire.decode(cid, d)
                emcy.append({"i": i, "t": t, "code": int(m.emcy_error_code), "state": int(m.emcy_state),
                             "detail": int(m.emcy_detail)})
            elif cid == tq_id:
                raw = wire.unpack_raw(tq_name, d, cid)        # CRC checked: a flood's frame is not ours
                if grouped:
                    k = None if k_newest is None else (k_newest - ((k_newest - raw[i_tq_k]) & 1)) & 0xFFFF
                else:
                    k = raw[i_tq_k]
                torques.append((i, t, k, raw[i_tq_tau]))
            elif cid == tm_id:
                raw = wire.unpack_raw(tm_name, d, cid)
                telemetry = {"deadline_misses": raw[3], "e2e_error_count": raw[5], "rx_reject_count": raw[6],
                             "late_max_us": raw[8]}
        except (wire.WireError, ValueError):
            rejected += 1      # a driver's id with a wrong length or CRC: a flood's frame, not the driver's
    return {"transitions": transitions, "emcy": emcy, "torques": torques, "telemetry_last": telemetry,
            "frames_not_decodable": rejected}


def _exit_line(log: Path) -> str | None:
    if not log.exists():
        return None
    lines = [ln for ln in log.read_text(errors="replace").splitlines() if ": exit:" in ln]
    return lines[-1] if lines else None


def safe_state(view: dict, frames, node: int, case: Case, stopped_at: int | None = None) -> dict:
    """The first fault EMCY of the node and when torque went to 0 (module docstring); `stopped_at`:
    the period a lockstep run stopped in (None: it completed)."""
    faults = [e for e in view["emcy"] if 300 <= e["code"] < 400]
    if not faults:
        return {"fault": False}
    em = faults[0]
    after = [(i, t, k16, tau) for (i, t, k16, tau) in view["torques"] if i > em["i"]]
    res: dict = {"fault": True, "code": em["code"], "emcy_t": em["t"],
                 "torque_zero_after_fault": all(tau == 0 for *_, tau in after),
                 "torque_frames_after_fault": len(after)}
    if case.mode == "lockstep" and case.grouped and not after and stopped_at is not None and case.nominal_periods is None:
        # layout 2: a drive does not step on the CYCLE that trips it and answers it with no
        # TORQUE_SLIM, so the lockstep run stops in that period: the first period the drive did
        # not drive a torque in (its board got torque 0 at the transition, node_note_state)
        res["safe_k"] = stopped_at
        if case.trip_k is not None:
            res["time_to_safe_periods"] = stopped_at - case.trip_k
            res["time_basis"] = "cycle index (the run stopped at the CYCLE that tripped it)"
    elif case.mode == "lockstep" and after and after[0][2] is not None and case.nominal_periods is None:
        k_safe = after[0][2]
        res["safe_k"] = k_safe
        if case.trip_k is not None:
            res["time_to_safe_periods"] = (k_safe - case.trip_k) % 65536
            res["time_basis"] = "cycle index"
    elif case.mode == "lockstep":
        # layout 2: the group's CYCLE is its SYNC
        sync_id = wire.step_trigger_id(node, case.grouped)
        name = "CYCLE" if case.grouped else "SYNC"
        syncs = [t for (t, cid, d, fd) in frames if cid == sync_id and t <= em["t"]]
        if syncs:
            res["time_to_safe_periods"] = round((em["t"] - syncs[-1]) / TS_S, 1)
            res["time_basis"] = f"wall time since the last {name} / Ts"
    else:
        # the last input the plant side sent the node before the fault: its ENCODER (layout 1 on the
        # bus), its group's CYCLE (layout 2)
        enc_id = wire.step_trigger_id(node, True) if case.grouped else wire.can_id(wire.Encoder, node)
        name = "CYCLE" if case.grouped else "ENCODER"
        idx = [i for i, (t, cid, d, fd) in enumerate(frames) if cid == enc_id and i < em["i"]]
        if idx:
            n_tq = sum(1 for (i, *_rest) in view["torques"] if idx[-1] < i < em["i"])
            res["time_to_safe_periods"] = n_tq
            res["time_basis"] = f"driver clock periods (TORQUE frames) since the last {name}"
    return res


def frames_lost(frames, sent: int, injected_drops: int, torque_received: int, nodes: Sequence[int],
                grouped: bool = False) -> dict:
    if grouped:
        cyc_ids = {wire.step_trigger_id(n, True) for n in nodes}
        tq_ids = {wire.can_id(wire.TorqueSlim, n) for n in nodes}
    else:
        cyc_ids = {wire.can_id(wire.Sync)} | {wire.can_id(t, n) for n in nodes for t in (wire.Encoder, wire.Setpoint)}
        tq_ids = {wire.can_id(wire.Torque, n) for n in nodes}
    logged = sum(1 for f in frames if f[1] in cyc_ids)
    tq_logged = sum(1 for f in frames if f[1] in tq_ids)
    return {"plant_sent": sent, "injected_drops": injected_drops, "plant_frames_logged": logged,
            "sent_not_logged": sent - logged, "torque_logged": tq_logged, "torque_received_by_plant": torque_received,
            "torque_lost_to_plant": tq_logged - torque_received,
            "note": "sent_not_logged: frames the plant sent that candump did not record (it falls behind "
                    "under a flood); logged counts include other senders' frames on the same ids (a flood)"}


# ---------------------------------------------------------------------------------------------
# running a case (inside the bus)

def running_processes(names: Sequence[str] = PROCESS_NAMES) -> list[dict]:
    """Processes of these names alive now (from /proc), zombies excluded."""
    found = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            comm = (d / "comm").read_text().strip()
            state = (d / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue           # the process exited between the listing and the read: not running
        if comm in names and state != "Z":
            found.append({"pid": int(d.name), "comm": comm})
    return found


def _start_drivers(pg: ProcessGroup, setup, case: Case, iface: str, out: Path) -> dict:
    limits = dict(case.limits)
    # the E2E and watchdog cases without authentication: with it a corrupted frame fails its MAC
    # before the E2E sees it (tests/test_fw_node_auth.py)
    return {"limits": limits, "children": start_drivers(pg, iface, out, setup.joints, case.mode, limits,
                                                        grouped=case.grouped, io_iface=IO_IFACE if case.io else None,
                                                        keys=None)}


def _session(setup, case: Case, iface: str, pg: ProcessGroup, io_link=None) -> RigSession:
    """The drivers booted and started (their parameters are the files', no writes over CAN)."""
    session = RigSession(setup, lambda ids: RawCanBus(iface, ids), NODES, pg.check_alive, lambda s: None,
                         timeouts_s=(10.0, 5.0), limits=case.limits, mode=case.mode, io_link=io_link,
                         grouped=case.grouped)
    session.wait_booted()
    session.nmt(wire.NmtCommand.START, wire.DriverState.OPERATIONAL)
    return session


def run_case(case: Case, iface: str, out: Path, progress=print) -> dict:
    if case.name == "kill_rig":
        return run_kill_rig(case, iface, out)
    if case.kill_node_at is not None:
        return run_kill_driver(case, iface, out)
    out.mkdir(parents=True, exist_ok=True)
    setup = load_setup()
    ff = feedforward_for(setup)
    sp = quantized_setpoints(setpoints_for(CASE_CONFIG, ff))
    inj = case.injector()
    log = out / "can.log"
    t0 = time.monotonic()
    failed = None
    run = None
    power_end: dict[str, int] | None = None
    exit_codes: dict[str, int | None] = {}
    with ProcessGroup() as pg:
        with open(log, "wb") as logf:
            start_logger(pg, iface, logf)
            drv = _start_drivers(pg, setup, case, iface, out)
            io_link = None
            try:
                io_link = SocketIoLink(IO_IFACE, NODES, drop=case.io_drop) if case.io else None
                session = _session(setup, case, iface, pg, io_link)
                flood = []

                def on_cycle(k: int) -> None:
                    if case.cangen is not None and k == case.cangen_at:
                        c = pg.start("cangen", ["cangen", iface, *case.cangen], log_path=out / "cangen.log")
                        if "-n" in case.cangen:
                            # a burst of N frames: all of it on the bus before period k goes on (the
                            # lockstep drives wait for their step meanwhile). Started and left to
                            # itself, a loaded UML guest had not sent it before the run's last
                            # period, and the case saw no flood (a fresh clone's CI)
                            try:
                                c.proc.wait(timeout=30.0)
                            except subprocess.TimeoutExpired:
                                flood.append(c)     # stopped with the others after the run
                        else:
                            flood.append(c)
                try:
                    run = session.run(CASE_CONFIG, ff, sp, case.mode, injector=inj, cycles=case.cycles,
                                      on_cycle=on_cycle)
                except HilRunFailed as e:
                    failed = str(e).splitlines()[0]
                    run = e.partial
                for c in flood:
                    pg.stop(c, signal.SIGINT)
                time.sleep(0.15)       # heartbeats and telemetry of the end into the log
                if io_link is not None:
                    # what each power stage holds now, before the drivers are stopped (the log is
                    # the control bus's: a drive that answers no TORQUE_SLIM after its fault shows
                    # its torque 0 only here)
                    io_link.poll()
                    power_end = {str(n): int(io_link.held.get(n, 0)) for n in NODES}
            finally:
                # drivers first (their last TELEMETRY goes out on SIGTERM), then the logger (flushes on SIGINT)
                for node, c in drv["children"].items():
                    alive_before = c.alive()
                    exit_codes[c.name] = pg.stop(c)
                    if not alive_before:
                        exit_codes[c.name] = c.proc.returncode
                time.sleep(0.05)
                stop_logger(pg)
                if io_link is not None:
                    io_link.close()
    orphans = running_processes()
    frames = canlog.read_log(log)
    res: dict = {"what": case.what, "mode": case.mode, "layout": case.layout, "on_io_link": case.io,
                 "power_stage_end": power_end, "cycles": case.cycles, "injected": inj.describe(),
                 "injected_events": inj.events[:20], "limits": drv["limits"], "trip_k": case.trip_k,
                 "expect": case.expect, "stated_safe_within_periods": case.safe_within,
                 "nominal_timeout_periods": case.nominal_periods,
                 "completed": failed is None, "failed": failed,
                 "cycles_run": int(run.result.t_s.size) if run is not None else 0,
                 "driver_exit": exit_codes, "orphans_after": orphans, "wall_s": round(time.monotonic() - t0, 2),
                 "plant": run.plant if run is not None else {}, "drivers": {}}
    if case.cangen is not None:
        res["injected"] = {"kind": "flood", "cangen": ["cangen", iface, *case.cangen], "from_period": case.cangen_at}
    if io_link is not None:
        res["io_link"] = io_link.view()
        if case.io_drop is not None:
            res["injected"] = {"kind": "io_link_lost", "what": case.what, "counts_dropped": io_link.dropped}
    for node in NODES:
        v = driver_view(frames, node, case.grouped)
        res["drivers"][str(node)] = {
            "transitions": [f"{x['state']}({x['error_code']})" if x["error_code"] else x["state"] for x in v["transitions"]],
            "emcy_codes": [e["code"] for e in v["emcy"]],
            "telemetry_last": v["telemetry_last"],
            "exit_line": _exit_line(out / f"joint_fw_node{node}.log"),
            "safe_state": safe_state(v, frames, node, case,
                                     None if failed is None or run is None else int(run.result.t_s.size))}
    res["frames"] = frames_lost(frames, run.frames_sent if run is not None else 0, inj.dropped,
                                run.frames_received if run is not None else 0, NODES, case.grouped)
    return res


def run_kill_driver(case: Case, iface: str, out: Path) -> dict:
    """The rig's own path (rig.run_inside): a driver SIGKILLed mid-run must fail the run with a
    reason naming it, stop every other process, and leave the CAN log and partial metrics."""
    node, k_kill = case.kill_node_at
    t0 = time.monotonic()
    killed = {}

    def on_cycle(k: int, pg: ProcessGroup) -> None:
        if k == k_kill:
            c = next(c for c in pg.children if c.name == f"joint_fw node {node}")
            os.kill(c.pid, signal.SIGKILL)
            killed.update(pid=c.pid, k=k)

    error = None
    try:
        run_inside([CASE_CONFIG], iface, out, mode=case.mode, compare=False, progress=lambda s: None,
                   cycles=case.cycles, on_cycle=on_cycle, grouped=case.grouped,
                   io_iface=IO_IFACE if case.io else None)
    except RigError as e:
        error = str(e)
    orphans = running_processes()
    try:
        metrics = json.loads((out / "metrics.json").read_text())
    except (OSError, ValueError) as e:
        metrics = {"unreadable": str(e)}     # the verdict then says the partial metrics are missing
    frames = canlog.read_log(out / "can.log")
    res = {"what": case.what, "mode": case.mode, "layout": case.layout, "on_io_link": case.io,
           "cycles": case.cycles, "expect": case.expect,
           "injected": {"kind": "kill", "signal": "SIGKILL", "node": node, "period": k_kill, "pid": killed.get("pid")},
           "completed": error is None, "failed": error, "error_lines": error.count("\n") + 1 if error else 0,
           "names_the_node": bool(error) and f"joint_fw node {node}" in error,
           "metrics_failed": metrics.get("failed"), "cycles_completed": metrics.get("cycles_completed"),
           "can_log_on_disk": (out / "can.log").exists(), "can_log_frames": len(frames),
           "orphans_after": orphans, "wall_s": round(time.monotonic() - t0, 2), "drivers": {}}
    for n in NODES:
        v = driver_view(frames, n, case.grouped)
        res["drivers"][str(n)] = {"transitions": [x["state"] for x in v["transitions"]],
                                  "last_torque_k": v["torques"][-1][2] if v["torques"] else None,
                                  "exit_line": _exit_line(out / f"joint_fw_node{n}.log")}
    return res


def run_kill_rig(case: Case, iface: str, out: Path) -> dict:
    """SIGKILL a rig process mid-run (it cannot clean up): PR_SET_PDEATHSIG must take its
    joint_fw and candump children down. Bounded: waits at most 60 s for the child to run and 5 s
    for the orphans to go."""
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    child = subprocess.Popen([sys.executable, "-m", "host.hil.faults", "--child-run", str(out), "--iface", iface],
                             stdout=subprocess.PIPE, stderr=open(out / "child.log", "wb"), cwd=str(REPO),
                             start_new_session=True)
    running = []
    try:
        buf = b""
        deadline = time.monotonic() + 60
        while b"RUNNING" not in buf and child.poll() is None:
            left = deadline - time.monotonic()
            if left <= 0:
                break
            if select.select([child.stdout], [], [], left)[0]:
                chunk = os.read(child.stdout.fileno(), 4096)
                if not chunk:
                    break
                buf += chunk
        running = running_processes()
        time.sleep(0.3)
        child.kill()
        child.wait(5)
        t_kill = time.monotonic()
        left = running_processes()
        while left and time.monotonic() - t_kill < 5.0:
            time.sleep(0.05)
            left = running_processes()
        gone_s = round(time.monotonic() - t_kill, 2)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    return {"what": case.what, "mode": "lockstep", "expect": case.expect,
            "injected": {"kind": "kill", "signal": "SIGKILL", "target": "the rig process (plant + ProcessGroup)"},
            "children_before_kill": running, "orphans_after": left, "children_gone_within_s": gone_s,
            "completed": True, "failed": None, "wall_s": round(time.monotonic() - t0, 2)}


def _child_run(out: Path, iface: str) -> int:
    """kill_rig's victim: drivers + candump + an endless lockstep exchange holding the start pose
    (no plant model: no numba compile, so the victim is up in a second or two); says RUNNING once
    100 periods ran."""
    setup = load_setup()
    case = Case("kill_rig_child", "")
    with ProcessGroup() as pg, open(out / "can.log", "wb") as logf:
        pg.start("candump", ["candump", "-L", iface], stdout=logf)
        _start_drivers(pg, setup, case, iface, out)
        _session(setup, case, iface, pg)
        pnode = BusMaster.on_iface(iface, NODES)
        hold = [(0, 0, 0, int(wire.Mode.PD))] * len(NODES)   # PD to angle 0 at count 0: torque 0
        k = 0
        while True:
            pnode.lockstep_cycle_raw(k, hold, counts=[0] * len(NODES))
            k += 1
            if k == 100:
                print("RUNNING", flush=True)


# ---------------------------------------------------------------------------------------------
# verdicts, table, CLI

def verdict(case: Case, r: dict) -> tuple[bool, str]:
    """Whether the case showed its safety property, and the one-line reaction."""
    if case.expect == "no_orphans":
        ok = not r["orphans_after"] and bool(r["children_before_kill"])
        return ok, f"children gone within {r['children_gone_within_s']} s, orphans {len(r['orphans_after'])}"
    if case.expect == "rig_failed":
        ok = (not r["completed"] and r["names_the_node"] and r["error_lines"] == 1 and bool(r["metrics_failed"])
              and r["can_log_on_disk"] and not r["orphans_after"])
        return ok, f"run failed: {r['failed']}"
    drivers = r["drivers"]
    faulted = {int(n): d["safe_state"] for n, d in drivers.items() if d["safe_state"]["fault"]}
    alive = all(v in (0, None) for v in r["driver_exit"].values())
    # on the I/O link a faulted drive's power stage holds torque 0 at the end (not only its answers)
    power = r.get("power_stage_end")
    stage_off = power is None or all(power[str(n)] == 0 for n in faulted)
    base = alive and not r["orphans_after"] and stage_off
    if case.expect == "no_fault":
        ok = base and not faulted and r["completed"]
        return ok, "bridged, no fault" if ok else f"faults {faulted}, completed {r['completed']}"
    if case.expect == "no_fault_rejects":
        # availability: what was not the stream was discarded and counted, and no joint stopped
        rejects = sum((d["telemetry_last"] or {}).get("rx_reject_count", 0) + (d["telemetry_last"] or {}).get("e2e_error_count", 0)
                      for d in drivers.values())
        ok = base and not faulted and r["completed"] and rejects > 0
        return ok, (f"no fault, {rejects} frames discarded by the drivers, completed {r['completed']}"
                    if ok else f"faults {({n: s['code'] for n, s in faulted.items()})}, rejects {rejects}, "
                               f"completed {r['completed']}")
    if case.expect == "survive":
        rejects = sum((d["telemetry_last"] or {}).get("rx_reject_count", 0) + (d["telemetry_last"] or {}).get("e2e_error_count", 0)
                      for d in drivers.values()) + r["plant"].get("torque_rejects", 0)
        allowed = case.fault_codes or (310, 311, 312, 320, 321, 330, 331)
        safe = all(s["code"] in allowed and s["torque_zero_after_fault"] for s in faulted.values())
        ok = base and rejects > 0 and safe
        return ok, (f"drivers alive, {rejects} frames rejected, completed {r['completed']}, "
                    f"faults {({n: s['code'] for n, s in faulted.items()}) or 'none'}")
    if case.expect == "group_stops":
        # lockstep, layout 2: the run stopped at the candidate naming every node of the group, which
        # then faulted as stated with torque 0
        named = bool(r["failed"]) and f"node(s) {list(case.fault_nodes)}" in r["failed"]
        ok = (alive and not r["orphans_after"] and stage_off and not r["completed"] and named
              and set(faulted) == set(case.fault_nodes)
              and all(s["code"] in case.fault_codes and s["torque_zero_after_fault"] for s in faulted.values()))
        codes = {n: s["code"] for n, s in faulted.items()}
        return ok, f"run stopped at period {r['cycles_run']}: {r['failed']}; FAULT {codes}"
    # fault
    ok = base and set(faulted) == set(case.fault_nodes)
    for n in case.fault_nodes:
        s = faulted.get(n)
        if s is None:
            continue
        ok = ok and s["code"] in case.fault_codes and s["torque_zero_after_fault"]
        if case.safe_within is not None:
            ok = ok and s.get("time_to_safe_periods") is not None and s["time_to_safe_periods"] <= case.safe_within
        if case.nominal_periods is not None:
            # a watchdog case: the fault must come from the stop, not before it (a stall)
            ok = ok and s.get("time_basis", "").startswith(("wall", "driver clock")) \
                and s["time_to_safe_periods"] >= case.nominal_periods - 1
    codes = {n: s["code"] for n, s in faulted.items()}
    times = {n: s.get("time_to_safe_periods") for n, s in faulted.items()}
    return ok, f"FAULT {codes}, time to safe state {times} periods"


def format_table(results: dict) -> str:
    lines = [f"{'case':<28}{'ok':<4}{'periods to safe':>16}{'lost':>6}  reaction", "-" * 110]
    for name, r in results.items():
        times = [str(d["safe_state"].get("time_to_safe_periods")) for d in r.get("drivers", {}).values()
                 if isinstance(d, dict) and d.get("safe_state", {}).get("fault")]
        lost = r.get("frames", {}).get("injected_drops", "")
        lines.append(f"{name:<28}{'yes' if r['ok'] else 'NO':<4}{','.join(times) or '-':>16}{lost!s:>6}  {r['reaction']}")
    return "\n".join(lines)


def _warm_up() -> None:
    """Compile the plant's integrator (numba) before any driver runs: a first-call JIT pause of
    seconds inside a lockstep run would look like a stopped SYNC to the drivers."""
    setup = load_setup()
    Plant(setup.robot, q0_rad=np.zeros(setup.n_joints)).advance(np.zeros(setup.n_joints), setup.ts_s)


def run_suite(selected: Sequence[str] | None, iface: str, out: Path, progress=print) -> dict:
    all_cases = cases()
    names = [c.name for c in all_cases]
    for s in selected or ():
        if s not in names:
            raise RigError(f"unknown case {s!r} (one of {', '.join(names)})")
    todo = [c for c in all_cases if not selected or c.name in selected]
    out.mkdir(parents=True, exist_ok=True)
    results: dict = {}
    t0 = time.monotonic()
    _warm_up()
    for c in todo:
        progress(f"fault case {c.name}: {c.what}")
        try:
            r = run_case(c, iface, out / "faults" / c.name)
        except FlexjointError as e:   # the case could not be run (not: the case failed its check)
            r = {"what": c.what, "error": str(e).splitlines()[0], "completed": False, "failed": str(e),
                 "orphans_after": running_processes()}
            ok, why = False, f"could not run: {r['error']}"
        else:
            ok, why = verdict(c, r)
        r["ok"], r["reaction"] = ok, why
        results[c.name] = r
        progress(f"  -> {'ok' if ok else 'NOT OK'}: {why}")
    doc = {"transport": os.environ.get("FLEXJOINT_BUS", "existing") + ":" + iface,
           "config": CASE_CONFIG, "ts_s": TS_S, "wall_s": round(time.monotonic() - t0, 1),
           "e2e": {"max_delta": 2, "max_errors": 2,
                   "budget": "one lost or corrupted frame in a row is bridged, two are a fault"},
           "cases": results}
    (out / "faults.json").write_text(json.dumps(doc, indent=2, default=str))
    progress(format_table(results))
    return doc


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m host.hil.faults", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="out/hil", help="folder of faults.json and faults/<case>/ (default: %(default)s)")
    ap.add_argument("--iface", default=os.environ.get("FLEXJOINT_IFACE", "vcan0"), help="CAN interface")
    ap.add_argument("--case", action="append", help="run only this case (repeatable)")
    ap.add_argument("--list", action="store_true", help="list the cases and exit")
    ap.add_argument("--child-run", help=argparse.SUPPRESS)
    ns = ap.parse_args(argv)
    if ns.list:
        for c in cases():
            print(f"{c.name:<28} {c.mode:<9} {c.layout:<10} {c.what}")
        return 0
    if ns.child_run:
        return _child_run(Path(ns.child_run), ns.iface)
    if not bus.iface_exists(ns.iface):
        print(f"host.hil.faults: no {ns.iface} here; run it on the bus: python -m host.hil.bus -- python -m host.hil.faults",
              file=sys.stderr)
        return 1
    try:
        doc = run_suite(ns.case, ns.iface, Path(ns.out), progress=lambda s: print(s, flush=True))
    except FlexjointError as e:
        print(f"host.hil.faults: {e}", file=sys.stderr)
        return 1
    bad = [n for n, r in doc["cases"].items() if not r["ok"]]
    print(f"faults: {len(doc['cases']) - len(bad)}/{len(doc['cases'])} cases showed their property"
          + (f"; not: {', '.join(bad)}" if bad else "") + f"; {Path(ns.out) / 'faults.json'}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
