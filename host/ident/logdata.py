"""A log segment as the fit needs it, with only the DBC and the description: per joint the
encoder count of every sample k and the torque applied on [t_k, t_k+1], which is the torque
commanded at sample k - d (d = actuation_delay_periods; 0 before the first command).

What is read is checked before it is used, and what is refused is named:
- the DBC must have every message and signal the description names (one line, not a KeyError);
- every frame of a stream the fit reads (a joint's encoder and torque frame ids) whose DBC message
  carries the E2E header (e2e_crc8 in byte 0, e2e_counter in byte 1: AUTOSAR profile 1, as
  firmware/dbc/flexjoint.dbc's cyclic frames) is judged as a drive judges what it receives
  (firmware/core/e2e.c, SAFETY_FIRST, one lost or corrupted frame bridged; the reference restarts
  at each segment's start, as a drive's counters restart at START): a CRC that does not match, a
  counter repeated, a counter out of sequence, or a length other than the DBC's, and the frame is
  dropped, counted by reason (LogFrames.summary). A CRC-8 catches every single flipped bit: a log
  with a bit flipped in a frame is never read as data;
- samples are paired by the index signal both messages carry (a 16-bit counter here, unwrapped); a
  segment with a missing sample, lost from the log or dropped above, stops with the sample named
  (and the frames dropped there), because a fit over a silently shifted torque, or over a frame
  that the CRC says is not what was sent, would be wrong without saying so;
- a segment the log does not cover to its end, or with fewer samples than the description states
  (`samples`), is refused as truncated (check_segments), before anything is fitted."""
from __future__ import annotations

import bisect
import collections
from dataclasses import dataclass
from typing import Sequence

import cantools
import numpy as np

from host.canbus import canlog, wire
from host.errors import IdentificationError
from host.ident.description import Description, ExperimentSegment, JointSignals
from host.loop.delay import delayed

# why a frame was dropped, in the order a summary lists them: the E2E verdicts that drop a frame
# (host/canbus/e2e.py judge_counter), a CRC that does not match, a length the DBC does not give
DROP_REASONS = {"crc": "a CRC that does not match", "repeated": "a counter repeated",
                "wrong_sequence": "a counter out of sequence", "length": "a length other than the DBC's"}
# the log lines that are not frames at all (host/canbus/canlog.py's kinds)
SKIP_REASONS = {"unparsed_lines": "a line that is not a candump -L line", "error_frames": "an error frame",
                "remote_frames": "a remote frame", "extended_id_frames": "an extended id"}
# the master waits for the power stages, not for TRACE: a segment's last step may be traced
# just after its end time, so a complete segment has `samples` or `samples - 1` inside it
END_SLACK_SAMPLES = 1
# candump -L writes microseconds: a segment's end written at full precision may be up to half of
# one after the time of its last frame as logged
LOG_TIME_RESOLUTION_S = 1e-6


@dataclass(frozen=True)
class JointSamples:
    counts: np.ndarray          # int64 [n]
    u_applied_nm: np.ndarray    # float64 [n]
    u_commanded_nm: np.ndarray  # float64 [n]


@dataclass(frozen=True)
class DroppedFrame:
    t_s: float
    can_id: int
    reason: str                 # a key of DROP_REASONS


@dataclass(frozen=True)
class LogFrames:
    """The log as the fit reads it: the frames kept, in time order, and what was not kept."""
    frames: list[canlog.LoggedFrame]
    dropped: tuple[DroppedFrame, ...]
    checked: int                # frames of the fit's streams judged (kept + dropped)
    skipped: dict[str, int]     # log lines that were no data frame, by SKIP_REASONS kind
    unprotected: tuple[str, ...]   # the fit's messages without an E2E header in the DBC: not judged

    def summary(self) -> str:
        """'N frames dropped: a CRC that does not match (n1), ...' (of the frames judged), and the
        lines that were no frame and the messages not protected, when there are any."""
        parts = [drop_text(count_dropped(self.dropped), f" of {self.checked} judged")]
        skipped = {k: v for k, v in self.skipped.items() if v}
        if skipped:
            parts.append(f"{sum(skipped.values())} log line(s) skipped: "
                         + ", ".join(f"{SKIP_REASONS.get(k, k)} ({v})" for k, v in skipped.items()))
        if self.unprotected:
            parts.append(f"not E2E-protected in the DBC, not judged: {', '.join(self.unprotected)}")
        return "; ".join(parts)


def count_dropped(dropped: Sequence[DroppedFrame], t_start_s: float = -np.inf, t_end_s: float = np.inf,
                  can_ids: frozenset[int] | None = None) -> dict[str, int]:
    """The frames dropped in [t_start_s, t_end_s] (of `can_ids`), by reason, in DROP_REASONS order."""
    c = collections.Counter(d.reason for d in dropped if t_start_s <= d.t_s <= t_end_s
                            and (can_ids is None or d.can_id in can_ids))
    return {r: c[r] for r in DROP_REASONS if c[r]}


def drop_text(by_reason: dict[str, int], of: str = "") -> str:
    n = sum(by_reason.values())
    if not n:
        return f"0 frames dropped{of}"
    return f"{n} frame(s) dropped{of}: " + ", ".join(f"{DROP_REASONS[r]} ({v})" for r, v in by_reason.items())


# --- the DBC --------------------------------------------------------------------------------------

def load_dbc(desc: Description) -> cantools.database.can.Database:
    """The description's DBC, with every message and signal the description names in it."""
    try:
        db = cantools.database.load_file(str(desc.dbc))
    except (OSError, cantools.database.UnsupportedDatabaseFormatError, ValueError) as e:
        raise IdentificationError(f"{desc.dbc}: cannot read the DBC ({str(e).splitlines()[0] if str(e) else e!r})"
                                  ) from None
    for j, sig in enumerate(desc.joints):
        for role, msg_name, signals in (("encoder", sig.encoder_message, (sig.encoder_signal, sig.index_signal)),
                                        ("torque", sig.torque_message, (sig.torque_signal, sig.index_signal))):
            try:
                m = db.get_message_by_name(msg_name)
            except KeyError:
                raise IdentificationError(f"joint {j}: the DBC {desc.dbc} has no message {msg_name!r} "
                                          f"(the description's {role}_message)") from None
            for s in signals:
                if s not in m.signal_tree:
                    what = "index_signal" if s == sig.index_signal else f"{role}_signal"
                    raise IdentificationError(f"joint {j}: message {msg_name} of the DBC {desc.dbc} has no "
                                              f"signal {s!r} (the description's {what})")
    return db


def _e2e_protected(m) -> bool:
    """Whether message `m` carries flexjoint's E2E header; a header elsewhere cannot be judged by
    this reader and is refused rather than read as every frame failing its CRC."""
    names = {s.name: s for s in m.signals}
    if "e2e_crc8" not in names and "e2e_counter" not in names:
        return False
    crc, ctr = names.get("e2e_crc8"), names.get("e2e_counter")
    if (crc is None or ctr is None or (crc.start, crc.length) != (0, 8) or (ctr.start, ctr.length) != (8, 4)
            or crc.byte_order != "little_endian" or ctr.byte_order != "little_endian"):
        raise IdentificationError(f"message {m.name}: an E2E header other than flexjoint's (e2e_crc8 bits 0-7, "
                                  "e2e_counter bits 8-11): this reader cannot judge it")
    return True


def _streams(desc: Description, db) -> dict[int, object]:
    """CAN id -> the DBC message of every stream the fit reads."""
    out = {}
    for sig in desc.joints:
        out[sig.encoder_frame_id] = db.get_message_by_name(sig.encoder_message)
        out.setdefault(sig.torque_frame_id, db.get_message_by_name(sig.torque_message))
    return out


# --- the log --------------------------------------------------------------------------------------

def _judge(frames: list[canlog.LoggedFrame], streams: dict[int, object], starts_s: Sequence[float]
           ) -> tuple[list, list[DroppedFrame], int]:
    """The frames kept and dropped, in the log's order (the order the logger received them).
    Each experiment starts its drives (NMT START), which restarts the counters they send
    (firmware/node/node_nmt.c), as it restarts their own receivers: a stream's reference restarts
    at every segment's start (`starts_s`, sorted), its first frame there judged as a first frame."""
    protected = {cid: _e2e_protected(m) for cid, m in streams.items()}
    last: dict[int, int | None] = collections.defaultdict(lambda: None)
    run_of: dict[int, int] = {}
    kept, dropped, checked = [], [], 0
    for f in frames:
        t, cid, data = f[0], f[1], f[2]
        m = streams.get(cid)
        if m is None:
            kept.append(f)       # not read by the fit: kept as logged
            continue
        checked += 1
        run = bisect.bisect_right(starts_s, t)
        if run_of.get(cid) != run:
            run_of[cid], last[cid] = run, None
        reason = None
        if len(data) != m.length:
            reason = "length"
        elif protected[cid]:
            if data[0] != wire.e2e_crc(cid, data):
                reason = "crc"       # the counter of a corrupted frame means nothing: the reference stays
            else:
                ctr = wire.counter_of(data)
                verdict = wire.judge_counter(ctr, last[cid])
                last[cid] = wire.next_reference(ctr, last[cid], verdict)
                reason = None if verdict in wire.E2E_ACCEPTED else verdict
        if reason is None:
            kept.append(f)
        else:
            dropped.append(DroppedFrame(t_s=t, can_id=cid, reason=reason))
    return kept, dropped, checked


def read_log(desc: Description, db: cantools.database.can.Database | None = None) -> LogFrames:
    """The log, its frames judged (module docstring), in time order."""
    db = db if db is not None else load_dbc(desc)
    if not desc.log.is_file():
        raise IdentificationError(f"{desc.log}: no such log")
    skipped: collections.Counter = collections.Counter()
    try:
        frames = canlog.read_log(desc.log, skipped)
    except OSError as e:
        raise IdentificationError(f"{desc.log}: cannot read the log ({e})") from None
    streams = _streams(desc, db)
    kept, dropped, checked = _judge(frames, streams, sorted(seg.t_start_s for seg in desc.experiments))
    unprotected = sorted({m.name for m in streams.values() if not _e2e_protected(m)})
    return LogFrames(frames=sorted(kept, key=lambda f: f[0]), dropped=tuple(dropped), checked=checked,
                     skipped=dict(skipped), unprotected=tuple(unprotected))


def read_frames(desc: Description) -> list[canlog.LoggedFrame]:
    """The log's frames that were kept, in time order (what segment_samples slices)."""
    return read_log(desc).frames


# --- the segments ---------------------------------------------------------------------------------

def check_segments(desc: Description, log: LogFrames) -> None:
    """Every segment of the description inside the log: a log that starts after a segment's
    start or ends before its end was cut inside it (the fit would read part of an experiment
    as if it were all of it)."""
    if not log.frames:
        raise IdentificationError(f"{desc.log}: no frame in the log")
    first, last = log.frames[0][0] - LOG_TIME_RESOLUTION_S, log.frames[-1][0] + LOG_TIME_RESOLUTION_S
    for seg in desc.experiments:
        if last < seg.t_end_s:
            raise IdentificationError(f"experiment {seg.name!r} [{seg.t_start_s}, {seg.t_end_s}] s: the log ends at "
                                      f"{log.frames[-1][0]} s, inside it (truncated): {desc.log}")
        if first > seg.t_start_s:
            raise IdentificationError(f"experiment {seg.name!r} [{seg.t_start_s}, {seg.t_end_s}] s: the log starts "
                                      f"at {log.frames[0][0]} s, inside it (truncated): {desc.log}")


def _unwrap16(idx: list[int]) -> np.ndarray:
    out = np.empty(len(idx), dtype=np.int64)
    base, last = 0, None
    for i, v in enumerate(idx):
        if last is not None and v < last and last - v > 32768:
            base += 65536
        out[i] = base + v
        last = v
    return out


def _read_joint(sig: JointSignals, enc_msg, tq_msg, inside: list) -> tuple[dict[int, int], dict[int, float],
                                                                            dict[int, float]]:
    """(index -> count, index -> torque, index -> log time) of one joint's frames in a segment."""
    enc_idx, enc, tq_idx, tq, t_of = [], [], [], [], []
    for t, cid, data, _fd in inside:
        if cid == sig.encoder_frame_id:
            m = enc_msg.decode(data, decode_choices=False)
            enc_idx.append(int(m[sig.index_signal]))
            enc.append(int(m[sig.encoder_signal]))
            t_of.append(t)
        if cid == sig.torque_frame_id:      # TRACE carries both: the same frame
            m = tq_msg.decode(data, decode_choices=False)
            tq_idx.append(int(m[sig.index_signal]))
            tq.append(float(m[sig.torque_signal]))
    if not enc_idx or not tq_idx:
        return {}, {}, {}
    ke, kt = _unwrap16(enc_idx).tolist(), _unwrap16(tq_idx).tolist()
    return dict(zip(ke, enc)), dict(zip(kt, tq)), dict(zip(ke, t_of))


def segment_samples(desc: Description, seg: ExperimentSegment, frames: list[canlog.LoggedFrame],
                    db: cantools.database.can.Database | None = None,
                    dropped: Sequence[DroppedFrame] = ()) -> dict[int, JointSamples]:
    """Every joint's samples of `seg`; `dropped` (LogFrames.dropped) only names what was dropped
    where a sample is missing."""
    db = db if db is not None else load_dbc(desc)
    d = desc.actuation_delay_periods
    # the log is in time order: the segment is one slice of it, read once for every joint
    times = [f[0] for f in frames]
    inside = frames[bisect.bisect_left(times, seg.t_start_s):bisect.bisect_right(times, seg.t_end_s)]
    out: dict[int, JointSamples] = {}
    for j in seg.joints:
        sig = desc.joints[j]
        counts, torque, t_of = _read_joint(sig, db.get_message_by_name(sig.encoder_message),
                                           db.get_message_by_name(sig.torque_message), inside)
        ids = frozenset((sig.encoder_frame_id, sig.torque_frame_id))
        here = count_dropped(dropped, seg.t_start_s, seg.t_end_s, ids)
        if not counts or not torque:
            raise IdentificationError(f"{seg.name}: joint {j}: no {sig.encoder_message} (0x{sig.encoder_frame_id:X}) "
                                      f"or {sig.torque_message} (0x{sig.torque_frame_id:X}) frame in "
                                      f"[{seg.t_start_s}, {seg.t_end_s}] s of {desc.log}"
                                      + (f" ({drop_text(here)})" if here else ""))
        k0, k1 = min(counts), max(counts)
        missing = [k for k in range(k0, k1 + 1) if k not in counts or k not in torque]
        if missing:
            c = collections.Counter("encoder" if k not in counts else "torque" for k in missing)
            before = max((k for k in t_of if k < missing[0]), default=k0)
            raise IdentificationError(f"{seg.name}: joint {j}: {len(missing)} sample(s) without a pair "
                                      f"({dict(c)}), the first at index {missing[0] - k0} of the segment (after "
                                      f"log time {t_of[before]:.6f} s); "
                                      + (f"{drop_text(here)} there" + (", the others lost from the log"
                                                                        if len(missing) > sum(here.values()) else "")
                                         if here else "lost from the log"))
        n = k1 - k0 + 1
        if seg.samples is not None and n < seg.samples - END_SLACK_SAMPLES:
            raise IdentificationError(f"{seg.name}: joint {j}: {n} samples, the description says {seg.samples} "
                                      f"(truncated: the last at log time {t_of[k1]:.6f} s, the segment ends at "
                                      f"{seg.t_end_s} s)" + (f"; {drop_text(here)} there" if here else ""))
        c_arr = np.array([counts[k] for k in range(k0, k1 + 1)], dtype=np.int64)
        u_cmd = np.array([torque[k] for k in range(k0, k1 + 1)], dtype=np.float64)
        out[j] = JointSamples(counts=c_arr, u_applied_nm=delayed(u_cmd, d), u_commanded_nm=u_cmd)
    return out
