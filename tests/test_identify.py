"""Identification (issue 10), as a specification:

- the test fixtures of the plant are what a lab's benches are (a clamped link does not move; a
  decoupled drive runs up to the speed where friction balances the torque);
- a log segment is read with only the DBC and the description, and a sample lost from it stops
  the fit with the sample named;
- a hidden parameter set (seeded, inside the stated ranges, not Table II) run through the
  experiments on the HIL (joint_fw drivers configured over CAN, the plant simulator in its test
  fixtures, every frame in the candump log; inside User Mode Linux where the kernel has no CAN) and
  fitted by the CLI from a copy of the log, the DBC and the description alone, in a folder that is
  not the project's: the files it writes load as they are; every parameter the
  experiments identify by design is within 5 % of its true value; the closed-loop RMS link error
  of I.full and II.FF+PD+VS with the identified model is within 10 % of the error with the true
  one; and what the 14-bit encoder cannot identify is reported as such by the fit itself.
"""
from __future__ import annotations

import io
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from host.canbus import wire
from host.errors import IdentificationError
from host.hil import bus
from host.ident import pipeline
from host.ident.description import load_description
from host.ident.logdata import read_frames, segment_samples
from host.paths import DBC
from host.loop.runs import load_setup
from tests.exclusive import cpu_heavy, once_per_run
from sim_plant.friction import motor_friction_nm
from sim_plant.params import load_plant_params
from sim_plant.paper_urdf import paper_robot
from sim_plant.plant import Plant, open_loop_theta

REPO = Path(__file__).resolve().parent.parent
HIDDEN_SEED = 20261215
IFACE = os.environ.get("FLEXJOINT_IFACE", "vcan0")
IO_IFACE = os.environ.get("FLEXJOINT_IO_IFACE", "vcan1")


def test_a_clamped_link_stays_where_it_was_clamped_while_the_motor_twists_the_joint():
    p = Plant(paper_robot(load_plant_params()), q0_rad=[0.3, -0.2], fixture="clamped")
    for _ in range(200):
        p.advance([150.0, -150.0], 1e-3)
    assert np.array_equal(p.q_rad, [0.3, -0.2])
    assert p.torsion_deg[0] > 0.05 and p.torsion_deg[1] < -0.05


def test_a_decoupled_drive_runs_up_to_the_speed_where_friction_balances_the_torque():
    params = load_plant_params()
    p = Plant(paper_robot(params), q0_rad=[0.0, 0.0], fixture="decoupled")
    for _ in range(12000):
        p.advance([20.0, -14.0], 1e-3)
    f = motor_friction_nm(params, p.dtheta_rad_s)
    assert np.allclose(f, [20.0, -14.0], atol=1e-3)
    assert np.array_equal(p.q_rad, [0.0, 0.0])


def test_the_fits_open_loop_model_integrates_exactly_as_the_plant_does():
    params = load_plant_params()
    u = np.random.default_rng(4).uniform(-200.0, 200.0, (300, 2))
    for fixture in ("clamped", "decoupled", "arm"):
        p = Plant(paper_robot(params), q0_rad=[0.0, 0.0], fixture=fixture)
        theta = []
        for k in range(u.shape[0]):
            theta.append(p.theta_rad)
            p.advance(u[k], 1e-3)
        assert np.array_equal(open_loop_theta(paper_robot(params), u, 1e-3, fixture), np.array(theta)), fixture


def test_an_unknown_fixture_is_refused():
    with pytest.raises(ValueError, match="fixture"):
        Plant(paper_robot(load_plant_params()), q0_rad=[0.0, 0.0], fixture="vise")


@pytest.fixture(scope="module")
def user_run(tmp_path_factory):
    """A hidden set through the experiments on the HIL (joint_fw drivers on the CAN bus, the
    bus logger), then the CLI on a stripped copy of what they wrote."""
    plan = bus.probe(IFACE, IO_IFACE)    # BusUnavailable where there is no bus: a failure, never a skip
    root = tmp_path_factory.mktemp("ident")

    def compute() -> dict:
        with cpu_heavy():       # a UML run and two fitting processes: not beside the fault suite
            return _user_run(root, plan)

    # minutes inside UML: once per run, whichever xdist worker asks first (the others read its files)
    return once_per_run("identify.json", compute,
                        lambda r: json.dumps({k: str(r[k]) for k in ("root", "user", "desc")} | {"metrics": r["metrics"]}),
                        lambda t: {k: (Path(v) if k != "metrics" else v) for k, v in json.loads(t).items()})


def _user_run(root: Path, plan) -> dict:
    true = pipeline.hidden_plant(load_plant_params(), HIDDEN_SEED)
    (root / "hidden.toml").write_text(pipeline.plant_toml_text(true, "the hidden set"))
    buf = io.BytesIO()
    r = bus.run_on_bus([sys.executable, "-m", "host", "identify", "--inside-bus", "--iface", IFACE,
                        "--io-iface", IO_IFACE, "--out", str(root / "rig"), "--true-plant", str(root / "hidden.toml"),
                        "--seed", "3"],
                       iface=IFACE, io_iface=IO_IFACE, cwd=REPO, out=buf, timeout_s=600)
    desc_path = root / "rig" / "experiments.toml"
    assert r.returncode == 0 and desc_path.exists(), \
        f"experiments failed ({plan.method}, exit {r.returncode}):\n{buf.getvalue().decode(errors='replace')[-3000:]}"
    # the user's folder: their log, their copy of the DBC, their description, nothing of the project
    user = root / "user"
    user.mkdir()
    shutil.copyfile(root / "rig" / "can.log", user / "my_robot.log")
    shutil.copyfile(DBC, user / "bus.dbc")
    text = desc_path.read_text().replace('log = "can.log"', 'log = "my_robot.log"')
    text = "\n".join('dbc = "bus.dbc"' if ln.startswith("dbc = ") else ln for ln in text.splitlines()) + "\n"
    (user / "experiments.toml").write_text(text)
    shutil.copyfile(root / "hidden.toml", user / "truth.toml")
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    r = subprocess.run([sys.executable, "-m", "host", "identify", "--log", "my_robot.log",
                        "--description", "experiments.toml", "--true-plant", "truth.toml", "--out", "out"],
                       cwd=user, env=env, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    return {"root": root, "user": user, "desc": desc_path,
            "metrics": json.loads((user / "out" / "metrics.json").read_text())}


@pytest.mark.hil
@pytest.mark.uml
def test_the_fit_reads_only_what_a_robots_control_bus_carries(user_run):
    """The log is the control bus of layout 2 with the encoders on the boards: no ENCODER frame, no
    CYCLE with a count in it; each joint is read from its drive's TRACE, one per step."""
    desc = load_description(user_run["desc"])
    frames = read_frames(desc)
    ids = {f[1] for f in frames}
    assert not ids & {wire.can_id(wire.Encoder, n) for n in (1, 2)}
    cycle_id = wire.can_id(wire.Cycle, 1)
    cycles = [wire.decode(cid, data)[1] for _, cid, data, _ in frames if cid == cycle_id]
    assert cycles and all(c.enc_valid == 0 for c in cycles)
    assert [(j.encoder_message, j.torque_message) for j in desc.joints] == [("TRACE", "TRACE")] * 2
    seg = desc.experiment("friction")
    n_steps = sum(1 for t, cid, *_ in frames if cid == cycle_id and seg.t_start_s <= t <= seg.t_end_s)
    k_traced = [wire.decode(cid, data)[1].cycle_index_lo for t, cid, data, _ in frames
                if cid == desc.joints[0].encoder_frame_id and seg.t_start_s <= t <= seg.t_end_s]
    # one TRACE per step, none missing (k mod 2^16 steps by one); the master waits for the power
    # stages, not for TRACE: the segment's last step may be traced just after its end time
    assert all((b - a) % 65536 == 1 for a, b in zip(k_traced, k_traced[1:]))
    assert n_steps - 1 <= len(k_traced) <= n_steps and n_steps > 20000


@pytest.mark.hil
@pytest.mark.uml
def test_the_description_points_only_at_the_users_files(user_run):
    d = load_description(user_run["user"] / "experiments.toml")
    assert d.log.parent == user_run["user"].resolve() and d.dbc.name == "bus.dbc"


@pytest.mark.hil
@pytest.mark.uml
def test_the_identified_files_load_as_they_are(user_run):
    s = user_run["metrics"]["sets"]["log"]
    setup = load_setup(plant_toml=s["plant_toml"], control_toml=s["control_toml"])
    assert setup.plant.encoder.counts_per_rev == 16384       # the drive's encoder, not the calibration one
    assert (user_run["user"] / "out" / "REPORT.md").exists()
    for png in s["plots"]:
        assert (user_run["user"] / "out" / png).stat().st_size > 10_000


@pytest.mark.hil
@pytest.mark.uml
def test_every_parameter_identified_by_design_is_within_5_percent_of_the_hidden_truth(user_run):
    cmp = user_run["metrics"]["sets"]["log"]["comparison"]
    errs = pipeline.identifiable_errors(cmp)
    names = {n for _, n, _ in errs}
    # friction and J for both joints; K1, K3, w, D and x_sat from the calibration encoder
    assert len(errs) == 2 * (6 + 5), sorted(names)
    bad = [(j, n, round(e, 4)) for j, n, e in errs if e > 0.05]
    assert not bad, bad
    # and the parameter files hold those fitted values: none of them was given the prior's instead
    replaced = [r["text"] for r in user_run["metrics"]["sets"]["log"]["not_identified"]
                if r["source"] == "prior" and r["name"] != "sigmoid_gamma_s_per_rad"]
    assert not replaced, replaced


@pytest.mark.hil
@pytest.mark.uml
def test_the_closed_loop_with_the_identified_model_is_within_10_percent_of_the_true_model(user_run):
    cl = user_run["metrics"]["sets"]["log"]["closed_loop"]
    assert set(cl) == {"I.full", "II.FF+PD+VS"}
    assert pipeline.worst_ratio(cl) <= 1.10, cl


@pytest.mark.hil
@pytest.mark.uml
def test_the_fit_itself_shows_that_14_bit_cannot_resolve_the_hysteresis(user_run):
    cmp = user_run["metrics"]["sets"]["log"]["comparison"]
    for j in ("0", "1"):
        coarse = cmp[j]["torsion:torsion"]
        corr = {frozenset((a, b)): abs(r) for a, b, r in cmp[j]["torsion:torsion correlated"]}
        # the elastic and the hysteretic share cannot be told apart: w and K1 move together
        assert corr.get(frozenset(("k1_nm_per_deg", "weight")), 0.0) > 0.99
        assert max(coarse[n]["ci95_rel_halfwidth"] for n in ("psi", "xi", "eta")) > 0.05
        # with the 24-bit calibration encoder the loop's size is fixed
        fine = cmp[j]["torsion:torsion_calibration"]
        assert abs(fine["x_sat_deg (derived)"]["rel_error"]) < 0.05


@pytest.mark.hil
@pytest.mark.uml
def test_a_sample_lost_from_the_log_stops_the_fit_with_the_sample_named(user_run):
    desc = load_description(user_run["desc"])
    frames = read_frames(desc)
    seg = desc.experiment("torsion")
    enc_id = desc.joints[0].encoder_frame_id
    inside = [i for i, f in enumerate(frames) if f[1] == enc_id and seg.t_start_s <= f[0] <= seg.t_end_s]
    del frames[inside[1234]]
    with pytest.raises(IdentificationError, match=r"torsion: joint 0: 1 sample\(s\) without a pair .* index 1234"):
        segment_samples(desc, seg, frames)
    assert segment_samples(desc, desc.experiment("friction"), frames)[0].counts.size > 20000


@pytest.mark.hil
@pytest.mark.uml
def test_a_description_without_a_clamped_experiment_is_refused(user_run, tmp_path):
    text = user_run["desc"].read_text()
    head, *exps = text.split("[[experiment]]")
    keep = [e for e in exps if 'kind = "decoupled"' in e]
    p = user_run["desc"].parent / "no_clamped.toml"
    p.write_text(head + "".join("[[experiment]]" + e for e in keep))
    with pytest.raises(IdentificationError, match="needs a 'decoupled' and a 'clamped'"):
        pipeline.identify(load_description(p), load_plant_params(), workers=1, progress=lambda s: None)
