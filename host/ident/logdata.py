"""A log segment as the fit needs it, with only the DBC and the description: per joint the
encoder count of every sample k and the torque applied on [t_k, t_k+1], which is the torque
commanded at sample k - d (d = actuation_delay_periods; 0 before the first command).

Samples are paired by the index signal both messages carry (a 16-bit counter here, unwrapped);
a segment with a missing sample stops with the sample named, because a fit over a silently
shifted torque would be wrong without saying so."""
from __future__ import annotations

import bisect
import collections
from dataclasses import dataclass

import cantools
import numpy as np

from host.canbus import canlog
from host.errors import IdentificationError
from host.ident.description import Description, ExperimentSegment
from host.loop.delay import delayed


@dataclass(frozen=True)
class JointSamples:
    counts: np.ndarray          # int64 [n]
    u_applied_nm: np.ndarray    # float64 [n]
    u_commanded_nm: np.ndarray  # float64 [n]


def _unwrap16(idx: list[int]) -> np.ndarray:
    out = np.empty(len(idx), dtype=np.int64)
    base, last = 0, None
    for i, v in enumerate(idx):
        if last is not None and v < last and last - v > 32768:
            base += 65536
        out[i] = base + v
        last = v
    return out


def read_frames(desc: Description) -> list[canlog.LoggedFrame]:
    """The log's frames in time order (what segment_samples slices)."""
    try:
        return sorted(canlog.read_log(desc.log), key=lambda f: f[0])
    except OSError as e:
        raise IdentificationError(f"{desc.log}: cannot read the log ({e})") from None


def segment_samples(desc: Description, seg: ExperimentSegment, frames: list[canlog.LoggedFrame],
                    db: cantools.database.can.Database | None = None) -> dict[int, JointSamples]:
    db = db if db is not None else cantools.database.load_file(str(desc.dbc))
    d = desc.actuation_delay_periods
    # the log is in time order: the segment is one slice of it, read once for every joint
    times = [f[0] for f in frames]
    inside = frames[bisect.bisect_left(times, seg.t_start_s):bisect.bisect_right(times, seg.t_end_s)]
    out: dict[int, JointSamples] = {}
    for j in seg.joints:
        sig = desc.joints[j]
        enc_msg, tq_msg = db.get_message_by_name(sig.encoder_message), db.get_message_by_name(sig.torque_message)
        enc: dict[int, int] = {}
        tq: dict[int, float] = {}
        enc_idx, tq_idx = [], []
        for _t, cid, data, _fd in inside:
            if cid == sig.encoder_frame_id:
                m = enc_msg.decode(data, decode_choices=False)
                enc_idx.append(int(m[sig.index_signal]))
                enc[len(enc_idx) - 1] = int(m[sig.encoder_signal])
            if cid == sig.torque_frame_id:      # TRACE carries both: the same frame
                m = tq_msg.decode(data, decode_choices=False)
                tq_idx.append(int(m[sig.index_signal]))
                tq[len(tq_idx) - 1] = float(m[sig.torque_signal])
        if not enc_idx or not tq_idx:
            raise IdentificationError(f"{seg.name}: joint {j}: no {sig.encoder_message} (0x{sig.encoder_frame_id:X}) "
                                      f"or {sig.torque_message} (0x{sig.torque_frame_id:X}) frame in "
                                      f"[{seg.t_start_s}, {seg.t_end_s}] s of {desc.log}")
        ke, kt = _unwrap16(enc_idx), _unwrap16(tq_idx)
        counts = dict(zip(ke.tolist(), (enc[i] for i in range(len(ke)))))
        torque = dict(zip(kt.tolist(), (tq[i] for i in range(len(kt)))))
        k0, k1 = int(ke.min()), int(ke.max())
        missing = [k for k in range(k0, k1 + 1) if k not in counts or k not in torque]
        if missing:
            c = collections.Counter("encoder" if k not in counts else "torque" for k in missing)
            raise IdentificationError(f"{seg.name}: joint {j}: {len(missing)} sample(s) without a pair "
                                      f"({dict(c)}), the first at index {missing[0] - k0} of the segment")
        c_arr = np.array([counts[k] for k in range(k0, k1 + 1)], dtype=np.int64)
        u_cmd = np.array([torque[k] for k in range(k0, k1 + 1)], dtype=np.float64)
        u_app = delayed(u_cmd, d)
        out[j] = JointSamples(counts=c_arr, u_applied_nm=u_app, u_commanded_nm=u_cmd)
    return out
