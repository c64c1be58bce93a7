"""Identification on bad input (issue 24 item 4), as a specification. A user's log, DBC and
description, each damaged as a user would damage them, are refused before anything is fitted,
in one line that names what is wrong; nothing is written from them:

- every frame the fit reads is judged by its E2E header as a drive judges what it receives (the
  same verdicts as firmware/core/e2e.c): a frame with one bit flipped is dropped (a CRC that does
  not match), a frame logged twice too (a counter repeated), a stale frame (a counter out of
  sequence); the drops are counted by reason, and a sample they take from a segment stops the fit
  with the sample named and why;
- a log with a gap stops the fit with its first missing sample named;
- a DBC without a signal the description names is one line naming the message, the signal and the
  DBC, not a KeyError;
- `--log FILE` is the log read, whatever the description's `log =` says; a missing one is refused
  before anything runs;
- a description without the 24-bit calibration segment is refused before the log is read, and a
  log cut inside a segment, or a segment short of its samples, is refused naming the segment;
- a parameter the data does not identify is reported, with the value the parameter files have
  instead (the prior's) and why.

The log is a real one: the identification experiments, shortened to one torque level each, on a MemoryBus with the drives'
own C node layer (host/ident/runner.py run_in_memory: the frames and E2E headers joint_fw sends),
recorded once per module in ~2 s; each test damages a copy."""
from __future__ import annotations

import json
import random
import re
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from host.__main__ import main as flexjoint
from host.canbus import wire
from host.control.fw import load_library
from host.errors import IdentificationError
from host.ident import fit, pipeline, runner
from host.ident.pipeline import TOGETHER
from host.ident.fit import FRICTION, SECTION, TORSION
from host.ident.description import ExperimentSegment, load_description
from host.ident.experiments import CALIBRATION_COUNTS_PER_REV, Experiment
from host.ident.logdata import read_log, segment_samples
from host.loop.runs import load_setup
from host.paths import DBC
from sim_plant.params import load_plant_params

STEPS = 310          # per experiment, not a multiple of the 15 counter values (each START restarts them)
_LINE = re.compile(r"^\((?P<t>[\d.]+)\) (?P<iface>\S+) (?P<id>[0-9A-Fa-f]{3})#(?P<fd>#[0-9A-Fa-f])?(?P<data>[0-9A-Fa-f]*)(?P<tail>.*)$")


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> Path:
    """The experiments' log and description, every experiment STEPS steps long."""
    setup = load_setup()
    cpr = setup.plant.encoder.counts_per_rev
    plan = [Experiment("friction", "decoupled", cpr, np.full(STEPS, 20.0)),
            Experiment("torsion", "clamped", cpr, np.full(STEPS, 100.0)),
            Experiment("torsion_calibration", "clamped", CALIBRATION_COUNTS_PER_REV, np.full(STEPS, 100.0))]
    return runner.run_in_memory(plan, load_plant_params(), setup, tmp_path_factory.mktemp("recorded"),
                                progress=lambda s: None)


@dataclass
class Line:
    """One candump -L line, its payload editable."""
    t_s: float
    can_id: int
    data: bytearray
    text: str

    def render(self) -> str:
        m = _LINE.match(self.text)
        return f"({m['t']}) {m['iface']} {m['id']}#{m['fd'] or ''}{self.data.hex().upper()}{m['tail']}"


def lines_of(log: Path) -> list[Line]:
    out = []
    for text in log.read_text().splitlines():
        m = _LINE.match(text)
        out.append(Line(float(m["t"]), int(m["id"], 16), bytearray.fromhex(m["data"]), text))
    return out


def write_lines(path: Path, lines: list[Line]) -> None:
    path.write_text("".join(ln.render() + "\n" for ln in lines))


class UserFolder:
    """A user's folder, as tests/test_identify.py's: their log, their copy of the DBC, their
    description (pointing at those two), nothing of the project."""

    def __init__(self, recorded: Path, root: Path) -> None:
        self.root = root
        self.log, self.dbc, self.desc = root / "my_robot.log", root / "bus.dbc", root / "experiments.toml"
        shutil.copyfile(recorded.parent / "can.log", self.log)
        shutil.copyfile(DBC, self.dbc)
        text = recorded.read_text().replace('log = "can.log"', 'log = "my_robot.log"')
        self.desc.write_text("\n".join('dbc = "bus.dbc"' if ln.startswith("dbc = ") else ln
                                       for ln in text.splitlines()) + "\n")
        self.description = load_description(self.desc)

    def trace_lines(self, lines: list[Line], joint: int, segment: str) -> list[int]:
        """Indices in `lines` of `joint`'s TRACE frames inside `segment`, in order."""
        seg = self.description.experiment(segment)
        cid = self.description.joints[joint].encoder_frame_id
        return [i for i, ln in enumerate(lines) if ln.can_id == cid and seg.t_start_s <= ln.t_s <= seg.t_end_s]

    def identify(self, workers: int = 1):
        return pipeline.identify(load_description(self.desc), load_plant_params(), workers=workers,
                                 progress=lambda s: None)

    def cli(self, capsys, monkeypatch, *extra: str) -> tuple[int, str, str]:
        """`python -m host identify --log my_robot.log --description experiments.toml`, in the folder."""
        monkeypatch.chdir(self.root)
        argv = ["identify", "--log", self.log.name, "--description", self.desc.name, "--out", "out",
                "--workers", "1", *extra]
        rc = flexjoint(argv)
        out, err = capsys.readouterr()
        return rc, out, err


@pytest.fixture
def user(recorded, tmp_path) -> UserFolder:
    return UserFolder(recorded, tmp_path)


# --- the baseline: an undamaged log is read whole ----------------------------------------------

def test_an_undamaged_log_is_read_whole_with_no_frame_dropped(user):
    log = read_log(user.description)
    assert log.dropped == () and log.checked == 2 * 3 * STEPS and log.unprotected == ()
    assert log.summary() == f"0 frames dropped of {2 * 3 * STEPS} judged"
    for seg in user.description.experiments:
        assert seg.samples == STEPS
        got = segment_samples(user.description, seg, log.frames, None, log.dropped)
        assert {j: s.counts.size for j, s in got.items()} == {0: STEPS, 1: STEPS}


# --- the E2E header: the drive's own verdicts ---------------------------------------------------

C_STATUS = ("initial", "ok", "ok_some_lost", "repeated", "wrong_sequence", "crc")


def test_the_log_reader_judges_a_stream_as_the_drives_own_e2e_receiver_does():
    """10,000 frames of counters and CRC results drawn at random (in sequence mostly, repeats,
    jumps, the invalid 15, corrupted frames): the verdict of every frame is the C receiver's."""
    ffi, lib = load_library()
    rx = ffi.new("jfw_e2e_rx_t *")
    assert lib.jfw_e2e_rx_init(rx, wire.E2E_MAX_DELTA_DEFAULT, 2) == 0
    status = ffi.new("jfw_e2e_status_t *")
    rng = random.Random(24)
    last, sent = None, 0
    for _ in range(10_000):
        r = rng.random()
        sent = (sent + (1 if r < 0.6 else 0 if r < 0.7 else rng.randrange(2, 15))) % 15
        counter = 15 if rng.random() < 0.02 else sent
        crc_ok = rng.random() > 0.1
        lib.jfw_e2e_classify(rx, counter, crc_ok, status)
        if crc_ok:
            verdict = wire.judge_counter(counter, last)
            last = wire.next_reference(counter, last, verdict)
        else:
            verdict = "crc"
        assert verdict == C_STATUS[status[0]], (counter, crc_ok)


def test_five_frames_with_one_data_bit_flipped_are_dropped_counted_and_stop_the_fit_naming_the_sample(user):
    lines = lines_of(user.log)
    flips = [(0, "friction", 40, 3 * 8 + 1), (0, "torsion", 100, 0 * 8 + 5), (1, "torsion", 7, 1 * 8 + 0),
             (1, "torsion_calibration", 200, 4 * 8 + 6), (0, "torsion_calibration", 250, 9 * 8 + 2)]
    # bits in the CRC, the counter, the cycle index, the count and the torque: a valid line each
    for joint, seg, k, bit in flips:
        i = user.trace_lines(lines, joint, seg)[k]
        lines[i].data[bit // 8] ^= 1 << (bit % 8)
    write_lines(user.log, lines)
    log = read_log(user.description)
    assert sorted((d.reason, d.can_id) for d in log.dropped) == \
        sorted(("crc", user.description.joints[j].encoder_frame_id) for j, *_ in flips)
    assert log.summary().startswith(f"5 frame(s) dropped of {2 * 3 * STEPS} judged: a CRC that does not match (5)")
    with pytest.raises(IdentificationError, match=r"^friction: joint 0: 1 sample\(s\) without a pair .* at index 40 "
                                                  r"of the segment .*; 1 frame\(s\) dropped: a CRC that does not "
                                                  r"match \(1\) there$"):
        user.identify()


def test_the_cli_refuses_a_log_with_flipped_bits_in_one_line_and_writes_no_parameter_file(user, capsys, monkeypatch):
    lines = lines_of(user.log)
    i = user.trace_lines(lines, 1, "torsion")[123]
    lines[i].data[10] ^= 0x10
    write_lines(user.log, lines)
    rc, out, err = user.cli(capsys, monkeypatch)
    assert rc == 2
    assert err.splitlines() == ["error: torsion: joint 1: 1 sample(s) without a pair ({'encoder': 1}), the first at "
                                f"index 123 of the segment (after log time {_t(lines, user, 1, 'torsion', 122)} s); "
                                "1 frame(s) dropped: a CRC that does not match (1) there"]
    assert f"1 frame(s) dropped of {2 * 3 * STEPS} judged: a CRC that does not match (1)" in out
    assert not (user.root / "out" / "log" / "plant.toml").exists()


def _t(lines: list[Line], user: UserFolder, joint: int, seg: str, k: int) -> str:
    return f"{lines[user.trace_lines(lines, joint, seg)[k]].t_s:.6f}"


def test_a_frame_logged_twice_is_dropped_as_a_repeated_counter_and_costs_no_sample(user):
    lines = lines_of(user.log)
    i = user.trace_lines(lines, 0, "torsion")[50]
    write_lines(user.log, lines[:i + 1] + [lines[i]] + lines[i + 1:])
    log = read_log(user.description)
    assert [d.reason for d in log.dropped] == ["repeated"]
    assert "a counter repeated (1)" in log.summary()
    seg = user.description.experiment("torsion")
    assert segment_samples(user.description, seg, log.frames, None, log.dropped)[0].counts.size == STEPS


def test_a_stale_frame_replayed_later_is_dropped_out_of_sequence_and_stops_the_fit(user):
    lines = lines_of(user.log)
    idx = user.trace_lines(lines, 1, "torsion_calibration")
    # a frame of 7 steps before, valid CRC and all: its counter is 6 behind (delta 9 of 15)
    stale = Line(lines[idx[150]].t_s, lines[idx[143]].can_id, bytearray(lines[idx[143]].data), lines[idx[150]].text)
    write_lines(user.log, lines[:idx[150]] + [stale] + lines[idx[150]:])
    log = read_log(user.description)
    # the drive's receiver resynchronises on the jump, so the next genuine frame jumps back: two drops
    assert [d.reason for d in log.dropped] == ["wrong_sequence", "wrong_sequence"]
    with pytest.raises(IdentificationError, match=r"^torsion_calibration: joint 1: 1 sample\(s\) without a pair .* "
                                                  r"index 150 .* a counter out of sequence \(2\) there$"):
        user.identify()


# --- gaps ---------------------------------------------------------------------------------------

def test_a_log_with_a_gap_stops_the_fit_with_the_first_missing_sample_named(user):
    lines = lines_of(user.log)
    gone = set(user.trace_lines(lines, 0, "torsion")[200:210])
    write_lines(user.log, [ln for i, ln in enumerate(lines) if i not in gone])
    log = read_log(user.description)
    # the frame after the gap jumps 11 counters: out of sequence, as the drive would judge it
    assert [d.reason for d in log.dropped] == ["wrong_sequence"]
    with pytest.raises(IdentificationError, match=r"^torsion: joint 0: 11 sample\(s\) without a pair .* index 200 "
                                                  r"of the segment .*; 1 frame\(s\) dropped: a counter out of "
                                                  r"sequence \(1\) there, the others lost from the log$"):
        user.identify()
    # the other segments and joints are read whole
    for seg in ("friction", "torsion_calibration"):
        got = segment_samples(user.description, user.description.experiment(seg), log.frames, None, log.dropped)
        assert {j: s.counts.size for j, s in got.items()} == {0: STEPS, 1: STEPS}


# --- the DBC ------------------------------------------------------------------------------------

@pytest.mark.parametrize("old, new, named", [
    (" SG_ enc_count :", " SG_ enc_cnt :", r"message TRACE of the DBC \S*bus.dbc has no signal 'enc_count' "
                                           r"\(the description's encoder_signal\)"),
    (" SG_ cycle_index_lo : 16|16", " SG_ cycle_idx : 16|16", r"message TRACE of the DBC \S*bus.dbc has no signal "
                                                             r"'cycle_index_lo' \(the description's index_signal\)"),
    ("BO_ 1664 TRACE:", "BO_ 1664 TRACE_V2:", r"the DBC \S*bus.dbc has no message 'TRACE' "
                                              r"\(the description's encoder_message\)"),
])
def test_a_dbc_without_a_signal_the_description_names_is_one_line_naming_message_signal_and_dbc(
        user, capsys, monkeypatch, old, new, named):
    text = user.dbc.read_text()
    assert old in text
    user.dbc.write_text(text.replace(old, new))
    rc, out, err = user.cli(capsys, monkeypatch)
    assert rc == 2
    assert len(err.splitlines()) == 1 and re.fullmatch(r"error: joint 0: " + named, err.strip()), err


# --- --log --------------------------------------------------------------------------------------

def test_the_log_given_with_log_is_the_one_read_not_the_descriptions(user, capsys, monkeypatch):
    lines = lines_of(user.log)
    i = user.trace_lines(lines, 0, "friction")[10]
    lines[i].data[0] ^= 0x01
    other = user.root / "other.log"
    write_lines(other, lines)          # the description's my_robot.log stays undamaged
    monkeypatch.chdir(user.root)
    rc = flexjoint(["identify", "--log", "other.log", "--description", "experiments.toml", "--out", "out",
                    "--workers", "1"])
    out, err = capsys.readouterr()
    assert rc == 2 and f"fitting {other.resolve()}" in out
    assert "other.log: 1 frame(s) dropped" in out and "friction: joint 0: 1 sample(s) without a pair" in err


def test_a_missing_log_given_with_log_is_refused_before_anything_runs(user, capsys, monkeypatch):
    user.log.rename(user.root / "elsewhere.log")
    rc, out, err = user.cli(capsys, monkeypatch)
    assert (rc, out, err) == (2, "", "error: --log my_robot.log: no such file\n")
    assert not (user.root / "out").exists()


# --- the segments -------------------------------------------------------------------------------

def test_a_description_without_the_calibration_segment_is_refused_before_the_log_is_read(user):
    text = user.desc.read_text()
    head, *exps = text.split("[[experiment]]")
    kept = [e for e in exps if 'name = "torsion_calibration"' not in e]
    assert len(kept) == 2
    # and a log that is not there: the description is judged first
    user.desc.write_text(head.replace('log = "my_robot.log"', 'log = "not_recorded.log"')
                         + "".join("[[experiment]]" + e for e in kept))
    with pytest.raises(IdentificationError, match=r"^joint 0: no clamped experiment with a calibration encoder of "
                                                  r"2\^24 counts/rev or finer \(has 'friction' \(decoupled, 16384 "
                                                  r"counts/rev\), 'torsion' \(clamped, 16384 counts/rev\)\)"):
        user.identify()


def test_a_log_cut_inside_a_segment_is_refused_naming_the_segment(user):
    lines = lines_of(user.log)
    cut = user.trace_lines(lines, 1, "torsion_calibration")[180]
    write_lines(user.log, lines[:cut + 1])
    seg = user.description.experiment("torsion_calibration")
    with pytest.raises(IdentificationError, match=rf"^experiment 'torsion_calibration' \[{seg.t_start_s}, "
                                                  rf"{seg.t_end_s}\] s: the log ends at {lines[cut].t_s} s, inside "
                                                  r"it \(truncated\)"):
        user.identify()


def test_a_segment_short_of_its_samples_is_refused_as_truncated(user):
    """The drive stopped tracing early while the log went on: the log covers the segment, the
    joint's samples do not."""
    lines = lines_of(user.log)
    gone = set(user.trace_lines(lines, 1, "friction")[250:])
    write_lines(user.log, [ln for i, ln in enumerate(lines) if i not in gone])
    with pytest.raises(IdentificationError, match=rf"^friction: joint 1: 250 samples, the description says {STEPS} "
                                                  r"\(truncated"):
        user.identify()


# --- what the data cannot identify --------------------------------------------------------------

def test_a_parameter_the_data_cannot_identify_is_reported_with_the_value_used_instead_and_why(
        user, capsys, monkeypatch):
    """One torque level per experiment, 0.3 s each: the decoupled run-up shows one point of the
    friction curve, not its Stribeck shape. The fit completes; what it did not fix is reported,
    and the parameter files have the prior's value for it, which they load with."""
    rc, out, err = user.cli(capsys, monkeypatch)
    assert rc == 0, err
    s = json.loads((user.root / "out" / "metrics.json").read_text())["sets"]["log"]
    prior = load_plant_params()
    written = load_setup(plant_toml=s["plant_toml"], control_toml=s["control_toml"]).plant

    def value(p, name: str, j: int) -> float:
        return float(getattr(getattr(p, SECTION.get(name, "motor")), name)[j])

    stribeck = ("stribeck_nm", "stribeck_vel_s_per_rad", "stribeck_shape", "viscous_nms_per_rad")
    for j in (0, 1):
        mine = {r["name"]: r for r in s["not_identified"] if r["joint"] == j}
        assert set(stribeck) & {n for n, r in mine.items() if r["source"] == "prior"}, mine
        assert mine["sigmoid_gamma_s_per_rad"]["source"] == "prior"
        # one curve's parameters go to the prior together: never a mix of the prior's and the fit's
        for group in TOGETHER:
            to_prior = [n for n in group if mine.get(n, {}).get("source") == "prior"]
            assert to_prior in ([], list(group)), (group, to_prior)
        for n, r in mine.items():
            assert value(written, n, j) == pytest.approx(r["used"], rel=1e-12), n
            if r["source"] == "prior":
                assert r["used"] == value(prior, n, j), n
            assert f"[log] joint {j} {n}: not identified" in out and r["why"] in r["text"]
        # and what is not reported is the fit's, inside its bounds and its interval
        for n in set(FRICTION + TORSION) - set(mine):
            assert s["identified"][str(j)][n] == pytest.approx(value(written, n, j), rel=1e-12), n
    assert "Not identified by this log" in (user.root / "out" / "REPORT.md").read_text()


def test_a_dbc_whose_messages_carry_no_e2e_header_is_read_unjudged_and_says_so(user):
    """A user's DBC without flexjoint's E2E header: nothing to judge a frame by, and the summary
    says which messages went unjudged (the sample index still stops a gap)."""
    text = user.dbc.read_text()
    head, trace = text.split("BO_ 1664 TRACE:", 1)
    body, rest = trace.split("\n\n", 1)
    body = "\n".join(ln for ln in body.splitlines() if "e2e_" not in ln)
    user.dbc.write_text(head + "BO_ 1664 TRACE:" + body + "\n\n" + rest)
    log = read_log(user.description)
    assert log.unprotected == ("TRACE",) and log.dropped == ()
    assert log.summary().endswith("not E2E-protected in the DBC, not judged: TRACE")


def _torsion_result(rel: dict[str, float], corr_shape: float) -> "fit.FitResult":
    names = fit.TORSION
    value = {"k1_nm_per_deg": 300.0, "k3_nm_per_deg3": 5e4, "weight": 0.4, "psi": 300.0, "xi": 500.0, "eta": 1.5,
             "damping_nms_per_deg": 1.0}
    corr = np.eye(len(names))
    i = [names.index(n) for n in ("psi", "xi", "eta")]
    for a in i:
        for b in i:
            if a != b:
                corr[a, b] = corr_shape
    return fit.FitResult(joint=0, stage="torsion", names=names, value=value,
                         ci95={n: (value[n] / (1 + rel.get(n, 1e-3)), value[n] * (1 + rel.get(n, 1e-3))) for n in names},
                         rel_halfwidth={n: rel.get(n, 1e-3) for n in names}, correlation=corr, rms_residual=0.0,
                         residual_unit="rad", n_samples=1000, nfev=10)


def test_the_loop_sizes_interval_is_the_delta_methods_of_psi_xi_eta():
    # psi, xi, eta each +-20 %, strongly correlated along the valley that keeps x_sat: x_sat's own
    # interval, by the delta method, agrees with sampling the fit's log-normal intervals
    res = _torsion_result({"psi": 0.2, "xi": 0.2, "eta": 0.02}, corr_shape=0.9)
    hw = fit.x_sat_rel_halfwidth(res)
    names = ("psi", "xi", "eta")
    idx = [res.names.index(n) for n in names]
    sig = np.array([np.log1p(res.rel_halfwidth[n]) / 1.96 for n in names])
    cov = res.correlation[np.ix_(idx, idx)] * np.outer(sig, sig)
    z = np.random.default_rng(1).multivariate_normal(np.zeros(3), cov, 200_000)
    psi, xi, eta = (res.value[n] * np.exp(z[:, k]) for k, n in enumerate(names))
    log_x = -np.log(psi + xi) / eta
    mc = np.expm1(1.96 * np.std(log_x))
    assert hw == pytest.approx(mc, rel=0.05)


def test_a_loop_size_the_data_does_not_fix_sends_psi_xi_eta_to_the_prior_naming_it():
    prior = load_plant_params()
    seg = ExperimentSegment(name="torsion_calibration", kind="clamped", t_start_s=0.0, t_end_s=1.0,
                            counts_per_rev=CALIBRATION_COUNTS_PER_REV, joints=(0,), samples=1000)
    tight = pipeline._stage_not_identified(prior, 0, seg, _torsion_result({"psi": 0.02, "xi": 0.02}, 0.0))
    assert {r.name: r.source for r in tight if r.name in pipeline.SHAPE} == dict.fromkeys(pipeline.SHAPE, "fit")
    wide = pipeline._stage_not_identified(prior, 0, seg, _torsion_result({"psi": 0.3, "xi": 0.3, "eta": 0.1}, 0.0))
    rows = {r.name: r for r in wide if r.name in pipeline.SHAPE}
    assert {n: r.source for n, r in rows.items()} == dict.fromkeys(pipeline.SHAPE, "prior")
    assert all("x_sat" in r.why and "wider than +-5 %" in r.why for r in rows.values())
    assert all(r.used == float(getattr(prior.joint, r.name)[0]) for r in rows.values())
