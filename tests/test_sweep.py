"""Robustness sweeps (host/sweep/): the spec is checked field by field, the design follows from the
seed alone, each model error lands where the docs say, and a sweep on dask gives the same rows
whatever the number of workers, resumes where it stopped, and reports from its results."""
import dataclasses
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from host.errors import ConfigError
from host.loop.batch import run_batch
from host.loop.runs import feedforward_for, load_setup
from tests.exclusive import cpu_heavy
from host.sweep.design import PARAMETERS, expand
from host.sweep.freefall import FreeFallTask, run_free_fall_task
from host.sweep.model import Task, models_for, run_task, tasks_for
from host.sweep.report import _nominal, third_goal, write_report
from host.sweep.runner import dask_client, run_sweep
from host.sweep.spec import GROUPS, load_spec, parse_spec
from host.sweep.store import ResultStore

REPO = Path(__file__).resolve().parent.parent
DEFAULT = REPO / "host" / "sweep" / "studies" / "default.toml"

SMALL = """
[study]
name = "small"
seed = 11
configs = ["I.full", "II.FF+PD+VS"]
gain_units = ["deg"]

[[block]]
name = "nominal"
kind = "grid"
factors = { friction_error_rel = [0.0] }

[[block]]
name = "hysteresis"
kind = "grid"
factors = { hysteresis_error_rel = [-0.2, 0.2] }

[[block]]
name = "mc20"
kind = "monte_carlo"
draws = 2
factors = { friction_error_rel = { uniform = [-0.2, 0.2] }, inertia_error_rel = { uniform = [-0.2, 0.2] } }
"""


def _comparable(rows):
    """Rows by run id without the wall times (the only field that may differ between runs); NaN
    (a metric of a run that stopped early) as a string, so that equal rows compare equal."""
    def same(v):
        return "nan" if isinstance(v, float) and math.isnan(v) else v
    return {r["run_id"]: {k: same(v) for k, v in r.items() if k != "wall_s"} for r in rows}


@pytest.mark.parametrize("old, new, field", [
    ("friction_error_rel = [0.0]", "friction_eror_rel = [0.0]", "block[0].factors.friction_eror_rel"),
    ("hysteresis_error_rel = [-0.2, 0.2]", "hysteresis_error_rel = [-0.2, 5.0]",
     "block[1].factors.hysteresis_error_rel[1]"),
    ('kind = "monte_carlo"', 'kind = "random"', "block[2].kind"),
    ("draws = 2", "draws = 0", "block[2].draws"),
    ('configs = ["I.full", "II.FF+PD+VS"]', 'configs = ["I.ful"]', "study.configs"),
    ('gain_units = ["deg"]', 'gain_units = ["grad"]', "study.gain_units"),
    ("seed = 11", 'seed = "x"', "study.seed"),
])
def test_a_bad_spec_is_refused_naming_the_field(old, new, field):
    assert old in SMALL
    with pytest.raises(ConfigError) as e:
        parse_spec(SMALL.replace(old, new))
    assert str(e.value).startswith(field), str(e.value)


def test_a_sample_period_that_is_no_multiple_of_the_plant_step_is_refused():
    spec = parse_spec(SMALL.replace("friction_error_rel = [0.0]", "sample_period_s = [0.00105]"))
    with pytest.raises(ConfigError, match="sample_period_s"):
        expand(spec, load_setup())


def test_the_default_study_is_large_enough_and_covers_both_approaches():
    spec = load_spec(DEFAULT)
    tasks = tasks_for(spec, expand(spec, load_setup()))
    assert len(tasks) * len(spec.configs) >= 2000
    assert {"I.full", "II.FF+PD+VS"} <= set(spec.configs)
    levels = {round(abs(t.point.errors[GROUPS[g][0]]), 3) for t in tasks for g in GROUPS}
    assert {0.05, 0.1, 0.2, 0.3} <= levels


def test_the_design_follows_from_the_seed_alone():
    setup = load_setup()
    a, b = expand(parse_spec(SMALL), setup), expand(parse_spec(SMALL), setup)
    c = expand(parse_spec(SMALL.replace("seed = 11", "seed = 12")), setup)
    assert a == b
    mc = [p for p in a if p.block == "mc20"]
    assert mc != [p for p in c if p.block == "mc20"]
    # each parameter of a drawn group gets its own draw, within the bounds; the others stay 0
    for p in mc:
        drawn = [p.errors[k] for k in GROUPS["friction"] + GROUPS["inertia"]]
        assert len(set(drawn)) == len(drawn) and all(-0.2 <= e <= 0.2 for e in drawn)
        assert all(p.errors[k] == 0.0 for k in GROUPS["hysteresis"] + GROUPS["damping"])


def test_each_model_error_goes_where_the_docs_say():
    spec = parse_spec(SMALL)
    point = expand(spec, load_setup())[0]
    errors = {k: 0.0 for k in PARAMETERS} | {"fc_nm": 0.1, "k1_nm_per_deg": -0.2, "j_kgm2": 0.3,
                                               "link_inertia_kgm2": 0.25, "damping_nms_per_deg": -0.5}
    task = Task(dataclasses.replace(point, errors=errors), spec.configs, "deg", "equal", spec.thresholds)
    setup, plant, model, joints, payload = models_for(task)
    for jp, nom in zip(joints, setup.joints):
        assert jp.fc_nm == pytest.approx(1.1 * nom.fc_nm) and jp.k1_nm_per_deg == pytest.approx(0.8 * nom.k1_nm_per_deg)
        assert jp.j_kgm2 == pytest.approx(1.3 * nom.j_kgm2) and jp.fs_nm == nom.fs_nm
    nominal = setup.robot
    # the plant is the nominal robot ... but for D
    np.testing.assert_array_equal(plant.tree.inertia_kgm2, nominal.tree.inertia_kgm2)
    assert plant.motor == nominal.motor
    np.testing.assert_allclose(plant.joint.damping_nms_per_deg, 0.5 * nominal.joint.damping_nms_per_deg)
    # the model's links are 25 % heavier in rotation, its masses and drive as the plant's
    np.testing.assert_allclose(model.tree.inertia_kgm2, 1.25 * nominal.tree.inertia_kgm2)
    np.testing.assert_array_equal(model.tree.mass_kg, nominal.tree.mass_kg)
    assert payload == 0.0


UR5_SMALL = """
[study]
name = "ur5_small"
seed = 3
robot = "ur5"
configs = ["II.FF+PD+VS"]
gain_units = ["rad"]

[[block]]
name = "nominal"
kind = "grid"
factors = { inertia_error_rel = [0.0, 0.2], payload_kg = [0.0, 3.0] }
"""


def test_a_sweep_runs_on_ur5_with_a_row_column_per_joint():
    spec = parse_spec(UR5_SMALL)
    setup = load_setup(robot="ur5", gain_unit="rad")
    tasks = tasks_for(spec, expand(spec, setup))
    assert len(tasks) == 4 and all(t.n_joints == 6 for t in tasks)
    with cpu_heavy():
        nominal = run_task(tasks[0])[0]
        heavy = run_task(tasks[1])[0]
        m = run_batch("II.FF+PD+VS", feedforward_for(setup), setup.robot, setup.joints).metrics(
            setup.traj.p.t_return_end_s)
    # the nominal point's row holds the robot's own run, joint by joint
    assert [nominal[f"rms_deg_j{i}"] for i in range(1, 7)] == m["rms_deg"]
    assert nominal["rms_deg"] == max(m["rms_deg"]) and nominal["stop"] == 0
    assert nominal["status"] == ("ok" if max(m["rms_deg"]) <= spec.thresholds.rms_deg else "breakdown")
    assert heavy["payload_kg"] == 3.0 and heavy["rms_deg"] != nominal["rms_deg"]


def test_the_paper_arms_own_choices_are_refused_for_another_robot():
    with pytest.raises(ConfigError, match="mass_convention and \\[free_fall\\] are the paper's arm's"):
        parse_spec(UR5_SMALL.replace('robot = "ur5"', 'robot = "ur5"\nmass_convention = "half"'))


def test_the_nominal_point_is_the_papers_run(setup, ff):
    """No error, nominal conditions: the sweep's rows hold the metrics of the paper's study run in
    the compiled loop on the packaged parameters, exactly."""
    spec = parse_spec(SMALL.replace('gain_units = ["deg"]', 'gain_units = ["rad"]'))
    task = tasks_for(spec, expand(spec, setup))[0]
    assert task.point.block == "nominal"
    rows = {r["config"]: r for r in run_task(task)}
    for c in spec.configs:
        m = run_batch(c, ff, setup.robot, setup.joints).metrics(setup.traj.p.t_return_end_s)
        assert [rows[c]["rms_deg_j1"], rows[c]["rms_deg_j2"]] == m["rms_deg"]
        assert [rows[c]["final_deg_j1"], rows[c]["final_deg_j2"]] == m["final_deg"]
        assert rows[c]["status"] == "ok"


def test_the_same_sweep_on_one_and_two_workers_gives_the_same_rows_and_resumes(tmp_path):
    spec = parse_spec(SMALL)
    with cpu_heavy():       # its worker processes: not beside the HIL fault suite (tests/exclusive.py)
        s1 = run_sweep(spec, tmp_path / "w1", workers=1, progress=lambda s: None)
        s2 = run_sweep(spec, tmp_path / "w2", workers=2, progress=lambda s: None)
    assert (s1.workers, s2.workers) == (1, 2)
    rows1 = ResultStore(tmp_path / "w1" / "results").rows()
    rows2 = ResultStore(tmp_path / "w2" / "results").rows()
    assert len(rows1) == s1.runs_total == 5 * 2
    assert _comparable(rows1) == _comparable(rows2)

    # interrupted: one model's rows lost; the same command runs only that one again
    store = ResultStore(tmp_path / "w1" / "results", key="task_id")
    lost = rows1[0]["task_id"]
    for p in (tmp_path / "w1" / "results").glob("part-*.parquet"):
        p.unlink()
    store.add([r for r in rows1 if r["task_id"] != lost])
    store.flush()
    with dask_client(workers=1) as client:
        s3 = run_sweep(spec, tmp_path / "w1", client=client, progress=lambda s: None)
        assert s3.runs_now == len(spec.configs) and s3.runs_done_before == len(rows1) - len(spec.configs)
        s4 = run_sweep(spec, tmp_path / "w1", client=client, progress=lambda s: None)
        assert s4.runs_now == 0
    assert _comparable(ResultStore(tmp_path / "w1" / "results").rows()) == _comparable(rows1)

    # another spec in the same folder is refused, not mixed in
    with pytest.raises(ConfigError, match="another spec"):
        run_sweep(parse_spec(SMALL.replace("seed = 11", "seed = 13")), tmp_path / "w1", progress=lambda s: None)

    # the report is written from these rows
    path = write_report(spec, rows1, [], tmp_path / "w1")
    text = path.read_text()
    for c in spec.configs:
        assert c in text
    assert (tmp_path / "w1" / "rms_vs_model_error.png").exists()
    nominal = {r["config"]: r for r in rows1 if r["block"] == "nominal"}
    assert f"{nominal['I.full']['rms_deg_j1']:.3g}" in text


def test_a_free_fall_task_reports_settling_and_creep():
    row, = run_free_fall_task(FreeFallTask("equal", (0.0, 0.0), 20.0))
    assert row["fall_id"] == "equal/+0.0,+0.0" and row["t_end_s"] == 20.0
    assert 0.0 < row["settle_time_s"] <= 20.0 and row["creep_deg_j1"] >= 0.0


def test_the_sweep_command_has_help_and_refuses_a_bad_spec_in_one_line(tmp_path):
    r = subprocess.run([sys.executable, "-m", "host", "sweep", "--help"], cwd=REPO, capture_output=True, text=True)
    assert r.returncode == 0 and "--scheduler" in r.stdout and "resume" in r.stdout
    bad = tmp_path / "bad.toml"
    bad.write_text(SMALL.replace("draws = 2", "draws = -1"))
    r = subprocess.run([sys.executable, "-m", "host", "sweep", str(bad), "--out", str(tmp_path / "o")], cwd=REPO,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and r.stderr.strip().startswith("error: block[2].draws"), r.stderr


# --- the third configuration's goal (issue 11 item 5), judged from the rows ------------------------

def _goal_row(block: str, group: str | None, e: float, config: str, rms: float, status: str = "ok") -> dict:
    row = {"block": block, "gain_unit": "deg", "config": config, "status": status, "rms_deg": rms,
           "level": abs(e)}
    row.update({f"err_{p}": 0.0 for p in PARAMETERS})
    if group:
        row.update({f"err_{p}": e for p in GROUPS[group]})
    return row


def _goal_rows(third_worst_friction: float, third_nominal: float = 0.04, status: str = "ok") -> list[dict]:
    rows = [_goal_row("nominal", None, 0.0, c, r) for c, r in (("I.full", 0.054), ("II.FF+PD+VS", 0.057),
                                                                 ("III.DOB", third_nominal))]
    for g in ("friction", "inertia"):
        for e in (-0.3, -0.2, 0.2, 0.3):
            rows += [_goal_row(g, g, e, "I.full", 1.3, "breakdown"), _goal_row(g, g, e, "II.FF+PD+VS", 1.3, "breakdown")]
            rms = third_worst_friction if (g == "friction" and e == 0.2) else 0.05
            rms = 5.0 if abs(e) > 0.2 else rms              # beyond +-20 %: not part of the goal
            rows.append(_goal_row(g, g, e, "III.DOB", rms, status if e == 0.2 else "ok"))
    return rows


def test_the_goal_holds_per_group_with_its_ratio_and_ignores_errors_beyond_20_percent():
    rows = _goal_rows(0.079)
    g = third_goal(rows, "deg", _nominal(rows))
    assert g["holds"] and g["nominal_holds"] and g["best_of_six"] == "I.full"
    assert g["groups"]["friction"]["ratio"] == pytest.approx(0.079 / 0.04) and g["groups"]["friction"]["runs"] == 2
    assert g["groups"]["inertia"]["ratio"] == pytest.approx(0.05 / 0.04)


def test_the_goal_fails_on_one_group_beyond_2x_a_fault_or_a_nominal_beyond_10_percent_of_the_best():
    rows = _goal_rows(0.081)
    g = third_goal(rows, "deg", _nominal(rows))
    assert not g["holds"] and not g["groups"]["friction"]["holds"] and g["groups"]["inertia"]["holds"]
    rows = _goal_rows(0.05, status="fault")                 # a run that did not end counts as infinite
    assert not third_goal(rows, "deg", _nominal(rows))["groups"]["friction"]["holds"]
    rows = _goal_rows(0.06, third_nominal=0.0595)            # 0.0595 / 0.054 = 1.10 > 1.1
    g = third_goal(rows, "deg", _nominal(rows))
    assert not g["nominal_holds"] and not g["holds"] and g["groups"]["friction"]["holds"]


def test_the_default_study_runs_the_third_configuration():
    assert "III.DOB" in load_spec(DEFAULT).configs
