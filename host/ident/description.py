"""The experiment description that comes with a log: which time segments of the candump log are
which experiment, on which fixture, with which encoder, and which DBC messages carry the encoder
count and the commanded torque of each joint. It is all the fitting knows besides the log and the
DBC (README "Identification" documents it for a user's own robot).

    log = "can.log"                      # candump -L log, relative to this file
    dbc = "flexjoint.dbc"                # the DBC the frames are decoded with
    sample_period_s = 0.001              # control period, s
    actuation_delay_periods = 1          # the torque commanded at sample k acts from k + d, periods
    torque_noise_nm = 0.1                # informational: what the log's author states, Nm

    [[joint]]                            # one table per joint, in joint order
    encoder_message = "TRACE"            # DBC message and signal of the motor encoder count
    encoder_frame_id = 0x681             # the CAN id it appears with on this bus
    encoder_signal = "enc_count"
    torque_message = "TRACE"             # DBC message and signal of the commanded torque, Nm
    torque_frame_id = 0x681              # (one message may carry both, as a drive's TRACE does)
    torque_signal = "tau_cmd_nm"
    index_signal = "cycle_index_lo"      # a sample counter both messages carry (pairs them)

    [[experiment]]
    name = "friction"
    kind = "decoupled"                   # "decoupled" (link off) or "clamped" (link fixed); from rest
    t_start_s = 1797349000.0             # log time of the first and last frame of the segment, s
    t_end_s = 1797349030.0
    counts_per_rev = 16384               # the encoder of this segment, counts per revolution
    joints = [0, 1]                      # joints excited in this segment
    samples = 30000                      # optional: the steps the experiment ran; a joint with
                                         # fewer samples in the segment (one fewer allowed: the
                                         # last step's frame may follow t_end_s) is truncated

The fit needs, for every joint, a "decoupled" segment and a "clamped" one with a calibration
encoder of 2^24 counts/rev or finer (the torsion: host/ident/pipeline.py IDENTIFIED_BY); a log
that does not cover every segment, or a segment short of its `samples`, is refused before fitting.
"""
from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from host.errors import IdentificationError

KINDS = ("decoupled", "clamped")


@dataclass(frozen=True)
class JointSignals:
    encoder_message: str
    encoder_frame_id: int
    encoder_signal: str
    torque_message: str
    torque_frame_id: int
    torque_signal: str
    index_signal: str = "cycle_index_lo"


@dataclass(frozen=True)
class ExperimentSegment:
    name: str
    kind: str
    t_start_s: float
    t_end_s: float
    counts_per_rev: int
    joints: tuple[int, ...]
    samples: int | None = None          # the steps the experiment ran, when the description says


@dataclass(frozen=True)
class Description:
    log: Path
    dbc: Path
    sample_period_s: float
    actuation_delay_periods: int
    joints: tuple[JointSignals, ...]
    experiments: tuple[ExperimentSegment, ...]
    torque_noise_nm: float | None = None
    source: Path | None = field(default=None, compare=False)

    def experiment(self, name: str) -> ExperimentSegment:
        for e in self.experiments:
            if e.name == name:
                return e
        raise IdentificationError(f"experiment {name!r}: not in the description "
                                  f"(has {', '.join(e.name for e in self.experiments)})")


def _get(table: dict, key: str, kind: type | tuple[type, ...], where: str):
    if key not in table:
        raise IdentificationError(f"{where}.{key}: missing")
    v = table[key]
    if isinstance(v, bool) or not isinstance(v, kind):
        raise IdentificationError(f"{where}.{key}: {v!r} is not a {kind}")
    return v


def load_description(path: str | Path) -> Description:
    p = Path(path)
    try:
        raw = tomllib.loads(p.read_text())
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise IdentificationError(f"{p}: cannot read the experiment description ({e})") from None
    base = p.parent
    joints = []
    for i, j in enumerate(raw.get("joint", [])):
        w = f"joint[{i}]"
        joints.append(JointSignals(
            encoder_message=_get(j, "encoder_message", str, w), encoder_frame_id=_get(j, "encoder_frame_id", int, w),
            encoder_signal=_get(j, "encoder_signal", str, w), torque_message=_get(j, "torque_message", str, w),
            torque_frame_id=_get(j, "torque_frame_id", int, w), torque_signal=_get(j, "torque_signal", str, w),
            index_signal=j.get("index_signal", "cycle_index_lo")))
    if not joints:
        raise IdentificationError(f"{p}: no [[joint]] table")
    exps = []
    for i, e in enumerate(raw.get("experiment", [])):
        w = f"experiment[{i}]"
        kind = _get(e, "kind", str, w)
        if kind not in KINDS:
            raise IdentificationError(f"{w}.kind: {kind!r} is not one of {', '.join(KINDS)}")
        js = tuple(int(x) for x in e.get("joints", range(len(joints))))
        if any(x < 0 or x >= len(joints) for x in js):
            raise IdentificationError(f"{w}.joints: {list(js)} outside 0..{len(joints) - 1}")
        t0, t1 = float(_get(e, "t_start_s", (int, float), w)), float(_get(e, "t_end_s", (int, float), w))
        if not t1 > t0:
            raise IdentificationError(f"{w}: t_end_s {t1} must be after t_start_s {t0}")
        samples = _get(e, "samples", int, w) if "samples" in e else None
        if samples is not None and samples < 1:
            raise IdentificationError(f"{w}.samples: {samples} is not a positive count")
        exps.append(ExperimentSegment(name=_get(e, "name", str, w), kind=kind, t_start_s=t0, t_end_s=t1,
                                      counts_per_rev=_get(e, "counts_per_rev", int, w), joints=js,
                                      samples=samples))
    if not exps:
        raise IdentificationError(f"{p}: no [[experiment]] table")
    ts = float(_get(raw, "sample_period_s", (int, float), "description"))
    noise = raw.get("torque_noise_nm")
    return Description(log=(base / _get(raw, "log", str, "description")).resolve(),
                       dbc=(base / _get(raw, "dbc", str, "description")).resolve(),
                       sample_period_s=ts,
                       actuation_delay_periods=int(_get(raw, "actuation_delay_periods", int, "description")),
                       joints=tuple(joints), experiments=tuple(exps),
                       torque_noise_nm=None if noise is None else float(noise), source=p)


def description_text(d: Description, relative_to: Path) -> str:
    """The TOML text of a description (paths relative to the folder it is written to when they
    are inside it)."""
    def rel(p: Path) -> str:
        try:
            return str(p.resolve().relative_to(relative_to.resolve()))
        except ValueError:
            return str(p.resolve())

    lines = ["# Identification experiments in the log beside this file (host/ident/description.py)",
             f'log = "{rel(d.log)}"', f'dbc = "{rel(d.dbc)}"',
             f"sample_period_s = {d.sample_period_s!r}", f"actuation_delay_periods = {d.actuation_delay_periods}"]
    if d.torque_noise_nm is not None:
        lines.append(f"torque_noise_nm = {d.torque_noise_nm!r}")
    for j in d.joints:
        lines += ["", "[[joint]]", f'encoder_message = "{j.encoder_message}"',
                  f"encoder_frame_id = 0x{j.encoder_frame_id:03X}", f'encoder_signal = "{j.encoder_signal}"',
                  f'torque_message = "{j.torque_message}"', f"torque_frame_id = 0x{j.torque_frame_id:03X}",
                  f'torque_signal = "{j.torque_signal}"', f'index_signal = "{j.index_signal}"']
    for e in d.experiments:
        lines += ["", "[[experiment]]", f'name = "{e.name}"', f'kind = "{e.kind}"',
                  f"t_start_s = {e.t_start_s!r}", f"t_end_s = {e.t_end_s!r}",
                  f"counts_per_rev = {e.counts_per_rev}", f"joints = {list(e.joints)}"]
        if e.samples is not None:
            lines.append(f"samples = {e.samples}")
    return "\n".join(lines) + "\n"
