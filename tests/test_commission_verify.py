"""The commissioning's robustness verification (host/commission/verify.py), as a specification:

- the plants are the seed's alone: every group off at once within the intervals plus the margin,
  the corners exactly at +-30 %, the payload steps up to the rated payload, the stress cases;
- a plant is the model with each field times (1 + e), the weight kept inside (0, 1);
- the verdict judges the nominal, interval, corner and payload plants (a fault, a breakdown, more
  than 2x the nominal each fail it, named), and reports the stress cases without judging them;
- on dask, every row is the compiled loop's own run of its plant, in the points' order.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from host.commission import design as D
from host.commission import verify as V
from host.control.feedforward import compute_feedforward
from host.hil.session import quantized_setpoints
from host.loop.batch import run_batch
from host.loop.closed_loop import setpoints_for
from host.loop.runs import load_setup
from sim_plant.paper_urdf import paper_robot
from tests.exclusive import cpu_heavy

SETUP = load_setup()
HW = {"coulomb_nm": 0.01, "k1_nm_per_deg": 0.05}


def test_the_plants_are_the_seeds_alone_and_of_every_kind():
    a, b = V.points(HW, 5.0, 6, seed=3), V.points(HW, 5.0, 6, seed=3)
    assert a == b
    assert V.points(HW, 5.0, 6, seed=4) != a
    kinds = [p.kind for p in a]
    assert kinds.count("nominal") == 1 and kinds.count("interval") == kinds.count("band") == 6
    assert kinds.count("corner") == kinds.count("stress") == 2 ** len(V.GROUPS)
    assert [p.payload_kg for p in a if p.kind == "payload"] == [f * 5.0 for f in V.PAYLOAD_STEPS]
    assert all(p.kind not in ("stress", "payload") for p in V.points(HW, 0.0, 2, seed=3))   # nothing to carry
    # each interval plant again without its payload: the band the validation (no payload) is judged in
    for i, bd in zip([p for p in a if p.kind == "interval"], [p for p in a if p.kind == "band"]):
        assert bd.errors == i.errors and bd.payload_kg == 0.0


def test_interval_draws_stay_within_the_interval_plus_the_margin_each_joint_on_its_own():
    pts = [p for p in V.points(HW, 5.0, 50, seed=1, n_joints=3) if p.kind == "interval"]
    for p in pts:
        assert 0.0 <= p.payload_kg <= 5.0
        errs = {name: e for _, name, e in p.errors}
        for sec, name, e in p.errors:
            h = V.MARGIN_REL + (0.0 if sec == "links" else HW.get(name, V.NOT_IDENTIFIED_REL))
            assert max(abs(x) for x in np.atleast_1d(e)) <= h
            if sec != "links":
                assert len(e) == 3
        assert errs["xi"] == errs["psi"]           # the loop's shape moves as one (x_sat)
    # the joints are drawn apart
    assert any(len(set(e)) == 3 for p in pts for sec, _, e in p.errors if sec != "links")


def test_corners_are_exactly_thirty_per_cent_in_every_group():
    corners = [p for p in V.points(HW, 5.0, 0, seed=1) if p.kind == "corner"]
    patterns = set()
    for p in corners:
        assert p.payload_kg == 0.0
        assert {abs(e) for _, _, e in p.errors} == {V.CORNER_REL}
        by_group = tuple(next(e for sec, n, e in p.errors if (sec, n) == g[0]) > 0 for g in V.GROUPS.values())
        patterns.add(by_group)
    assert len(patterns) == 2 ** len(V.GROUPS)


def test_a_plant_is_the_model_times_its_errors_with_the_weight_inside_its_range():
    p = V.PlantPoint("x", "corner", (("motor", "inertia_kgm2", 0.3), ("joint", "weight", 2.0),
                                     ("links", "inertia_kgm2", -0.2)), 0.0)
    got = V.plant_of(SETUP.plant, p)
    np.testing.assert_allclose(got.motor.inertia_kgm2, np.asarray(SETUP.plant.motor.inertia_kgm2) * 1.3)
    per_joint = V.plant_of(SETUP.plant, V.PlantPoint("y", "interval", (("joint", "k1_nm_per_deg", (0.1, -0.2)),), 0.0))
    np.testing.assert_allclose(per_joint.joint.k1_nm_per_deg, np.asarray(SETUP.plant.joint.k1_nm_per_deg) * [1.1, 0.8])
    assert got.links.inertia_kgm2 == pytest.approx(SETUP.plant.links.inertia_kgm2 * 0.8)
    assert all(0.0 < w < 1.0 for w in got.joint.weight)


def _row(name, kind, rms, status="ok", payload=0.0):
    return {"name": name, "kind": kind, "rms_deg": rms, "status": status, "payload_kg": payload, "message": ""}


def test_the_verdict_judges_the_worst_judged_plant_against_twice_the_nominal():
    base = [_row("nominal", "nominal", 0.02), _row("i", "interval", 0.03), _row("s", "stress", 0.5, "breakdown", 5.0)]
    v = V.verdict_of(base, 1.0, 2)
    assert v.passed and v.ratio == pytest.approx(1.5) and v.worst_stress_rms_deg == 0.5
    v = V.verdict_of(base + [_row("corner+-+-+", "corner", 0.041)], 1.0, 2)
    assert not v.passed and "corner+-+-+" in v.reasons[-1] and "2.05x" in v.reasons[-1]
    v = V.verdict_of(base + [_row("payload5kg", "payload", math.nan, "fault", 5.0)], 1.0, 2)
    assert not v.passed and any("payload5kg" in r and "fault" in r for r in v.reasons)


def test_on_dask_every_row_is_its_plants_own_compiled_run():
    ff0 = compute_feedforward(SETUP.traj, SETUP.robot, SETUP.joints, SETUP.ts_s)
    joints = D.designed_joints(SETUP.joints, D.design(SETUP.robot, SETUP.joints, ff0.q_r), "III.DOB")
    ff = compute_feedforward(SETUP.traj, SETUP.robot, joints, SETUP.ts_s)
    pts = [p for p in V.points(HW, 5.0, 1, seed=2) if p.kind in ("nominal", "interval")]
    pts.append(dataclasses.replace(pts[1], name="payload-only", kind="payload", errors=()))
    t_final = SETUP.traj.p.t_return_end_s
    with cpu_heavy():       # its worker processes: not beside the HIL fault suite (tests/exclusive.py)
        v = V.verify("III.DOB", ff, SETUP.plant, joints, t_final, pts, workers=2, progress=lambda s: None)
    assert [r["name"] for r in v.rows] == [p.name for p in pts]
    for p, r in zip(pts, v.rows):
        res = run_batch("III.DOB", ff, paper_robot(V.plant_of(SETUP.plant, p)), joints, payload_kg=p.payload_kg,
                        setpoints=quantized_setpoints(setpoints_for("III.DOB", ff)))
        assert r["rms_deg"] == float(max(res.metrics(t_final)["rms_deg"]))
    assert v.nominal_rms_deg == v.rows[0]["rms_deg"]


def test_a_payload_the_feed_forward_cannot_carry_within_the_torque_limit_is_found():
    ff0 = compute_feedforward(SETUP.traj, SETUP.robot, SETUP.joints, SETUP.ts_s)
    # the paper arm's 400 Nm carry 5 kg along Fig. 6's trajectory
    assert V.feasible_payload_kg("III.DOB", SETUP.traj, SETUP.robot, SETUP.joints, SETUP.ts_s, 5.0)[0] == 5.0
    # at 150 Nm they do not: the largest payload whose feed-forward stays within 90 % of it
    peak_nm = float(abs(ff0.u_tilde_r_nm).max())
    weak = [dataclasses.replace(jp, tau_max_nm=peak_nm * 1.2) for jp in SETUP.joints]
    kg, shares = V.feasible_payload_kg("III.DOB", SETUP.traj, SETUP.robot, weak, SETUP.ts_s, 20.0)
    assert 0.0 < kg < 20.0 and max(shares) > V.FEASIBLE_TORQUE_SHARE

    def share(m):
        ff = compute_feedforward(SETUP.traj, SETUP.robot.with_payload(m), weak, SETUP.ts_s)
        return float((abs(ff.u_tilde_r_nm).max(axis=0) / np.array([jp.tau_max_nm for jp in weak])).max())
    assert share(kg) <= V.FEASIBLE_TORQUE_SHARE < share(kg + 0.1)


def test_the_model_check_slows_only_the_joint_whose_loop_saturates_on_the_model():
    ur5 = load_setup(robot="ur5")
    ff0 = compute_feedforward(ur5.traj, ur5.robot, ur5.joints, ur5.ts_s)
    designed = D.designed_joints(ur5.joints, D.design(ur5.robot, ur5.joints, ff0.q_r), "III.DOB")
    ff = compute_feedforward(ur5.traj, ur5.robot, designed, ur5.ts_s)
    t_final = ur5.traj.p.t_return_end_s
    settled, notes = V.settle_on_model("III.DOB", ff, ur5.robot, designed, t_final)
    changed = [j for j, (a, b) in enumerate(zip(designed, settled)) if a.dob_bw_rad_s != b.dob_bw_rad_s]
    assert changed and len(notes) == len(changed) and all(f"joint {j + 1}:" in n for j, n in zip(changed, notes))
    before = run_batch("III.DOB", ff, ur5.robot, designed)
    after = run_batch("III.DOB", ff, ur5.robot, settled)
    for j in changed:
        assert before.saturated[:, j].mean() > V.SATURATED_MAX >= after.saturated[:, j].mean()
        assert after.metrics(t_final)["rms_deg"][j] < before.metrics(t_final)["rms_deg"][j]
    assert V.settle_on_model("I.full", ff, ur5.robot, designed, t_final) == (designed, [])
