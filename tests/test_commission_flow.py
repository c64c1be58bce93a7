"""A commissioning on the simulated robot (host/commission: python-can's virtual bus, the firmware's
node layer per drive, the plant behind the boards), as a specification:

- it checks the drives first and refuses a drive in FAULT, naming it, before anything runs;
- a verification that fails writes nothing: every drive still holds, and boots, its old block;
- a verification that passes writes each drive's block, STOREs it, sees its CRC in HEARTBEAT and
  again after RESET_NODE boots it from storage; the parameter file it writes is that block;
- the validation trajectory runs over the bus on the stored blocks, and its measured error is
  what the compiled loop gives on the same true plant, within the predicted band;
- the experiments run over the bus with the drives' TRACE on, and the log they leave is read
  back by the identification's own reader (a short plan here; `make commission` runs the whole);
- a drive that faults during an experiment, or leaves the bus, stops the commissioning with the
  experiment named and nothing stored;
- the command line takes its input or says in one line what is wrong.
"""
from __future__ import annotations

import dataclasses
import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from host.__main__ import main as cli_main
from host.commission import run as R
from host.commission.design import designed_joints, design
from host.commission.target import SimulatedRobot
from host.control import fw
from host.control.feedforward import compute_feedforward
from host.control.params import block_crc32
from host.drive import params as P
from host.drive.api import DriveNetwork
from host.canbus import wire
from host.canbus.wire import DriverState, NmtCommand
from host.errors import CommissionRefused
from host.ident.description import load_description
from host.ident.experiments import Experiment
from host.ident.logdata import check_segments, count_dropped, load_dbc, read_log, segment_samples
from host.hil.session import quantized_setpoints
from host.loop.batch import run_batch
from host.loop.closed_loop import setpoints_for
from host.loop.runs import load_setup
from host.paths import PLANT_TOML
from sim_plant.paper_urdf import paper_robot
from tests.exclusive import cpu_heavy

SETUP = load_setup()
NODES = (1, 2)


@pytest.fixture(autouse=True)
def _heavy():
    """The drives' 1 s watchdogs in wall time and the verification's dask workers: not beside the
    HIL fault suite (tests/exclusive.py)."""
    with cpu_heavy():
        yield


@pytest.fixture
def model_dir(tmp_path) -> Path:
    """A previous commissioning's model: Table II with 1 % intervals."""
    d = tmp_path / "model"
    d.mkdir()
    shutil.copyfile(PLANT_TOML, d / "plant.toml")
    (d / "identification.json").write_text(json.dumps({"halfwidth_rel": {"k1_nm_per_deg": 0.01}, "values": {},
                                                       "not_identified": []}))
    return d


def _opts(tmp_path, model_dir, **kw) -> R.Options:
    return R.Options(out=tmp_path / "out", draws=2, model=model_dir, **kw)


def _crcs(robot: SimulatedRobot) -> dict[int, int]:
    net = DriveNetwork(robot.bus(), own_bus=True)
    try:
        return {n: net.drive(n).heartbeat().param_crc32 for n in NODES}
    finally:
        net.close()


def test_a_drive_in_fault_is_refused_by_name_before_anything_runs(tmp_path, model_dir):
    # a drive started and then left without its master's cycle trips its SYNC watchdog (310)
    with SimulatedRobot(SETUP.plant, NODES, SETUP.joints, limits={"wd_sync_timeout_periods": 200}) as robot:
        net = DriveNetwork(robot.bus(), own_bus=True)
        try:
            net.send(wire.Nmt(NmtCommand.START, 2))
            net.drive(2).wait_state(DriverState.FAULT, timeout_s=5.0)
        finally:
            net.close()
        c = R.Commissioning(robot, _opts(tmp_path, model_dir))
        with pytest.raises(CommissionRefused, match=r"node 2 is in FAULT 310"):
            c.run()
        assert c.rec.steps_s.keys() == {"check_drives"}
        assert not c.rec.stored


def test_a_drive_another_master_runs_is_refused_by_name(tmp_path, model_dir):
    with SimulatedRobot(SETUP.plant, NODES, SETUP.joints) as robot:
        net = DriveNetwork(robot.bus(), own_bus=True)
        try:
            net.drive(1).nmt(NmtCommand.START)
            c = R.Commissioning(robot, _opts(tmp_path, model_dir))
            with pytest.raises(CommissionRefused, match=r"node 1 is OPERATIONAL"):
                c.run()
            assert not c.rec.stored
        finally:
            net.close()


@pytest.mark.parametrize("approach, payload_kg, why", [
    # I.full holds no payload: its verification runs and fails
    ("I.full", None, r"the worst plant .*at most 2x"),
    # 60 kg on the paper arm's last link: beyond its drives' 400 Nm, refused before the sweep
    ("III.DOB", 60.0, r"needs \d+ % of joint \d's tau_max"),
])
def test_a_failed_verification_writes_nothing(tmp_path, model_dir, approach, payload_kg, why):
    with SimulatedRobot(SETUP.plant, NODES, SETUP.joints) as robot:
        before = _crcs(robot)
        c = R.Commissioning(robot, _opts(tmp_path, model_dir, payload_kg=payload_kg, approach=approach))
        with pytest.raises(CommissionRefused, match="nothing was written") as e:
            c.run()
        assert any(re.search(why, r) for r in e.value.reasons), e.value.reasons
        assert not c.rec.stored and "store" not in c.rec.steps_s
        assert _crcs(robot) == before
        for n, d in robot.drives.drivers.items():       # and the storage: a reset boots the old block
            assert block_crc32(fw.block_values(d.stored)) == before[n]


def test_a_passed_verification_stores_checks_and_validates(tmp_path, model_dir):
    with SimulatedRobot(SETUP.plant, NODES, SETUP.joints) as robot:
        before = _crcs(robot)
        opts = _opts(tmp_path, model_dir)
        c = R.Commissioning(robot, opts)
        rec = c.run()
        assert rec.verdict.passed
        ffi, _ = fw.load_library()
        ff0 = compute_feedforward(SETUP.traj, SETUP.robot, SETUP.joints, SETUP.ts_s)
        joints = designed_joints(SETUP.joints, design(SETUP.robot, SETUP.joints, ff0.q_r), "III.DOB")
        after = _crcs(robot)
        for n, jp in zip(NODES, joints):
            values = fw.block_values(fw.params_to_c(ffi, jp, R.STORED_LIMITS, node_mode=R.MODE))
            want = block_crc32(values)
            s = rec.stored[str(n)]
            assert s["crc32"] == s["store_answer"] == s["heartbeat_after_store"] == s["heartbeat_after_reset"] \
                == f"0x{want:08X}"
            assert after[n] == want != before[n]
            # the file written is the block stored, in `flexjoint drive load`'s format
            assert list(P.load_file(rec.files[f"node{n}"]).values()) == values
        # the validation over the bus measured what the compiled loop gives on the true plant
        ff = compute_feedforward(SETUP.traj, SETUP.robot, joints, SETUP.ts_s)
        sp = quantized_setpoints(setpoints_for("III.DOB", ff))        # the setpoints at the wire's resolution
        res = run_batch("III.DOB", ff, paper_robot(SETUP.plant), joints, setpoints=sp)
        val = rec.validation
        np.testing.assert_array_equal(val["link_error_deg"], res.link_error_deg[:val["link_error_deg"].shape[0]])
        assert val["measured_rms_deg"] == float(max(res.metrics(SETUP.traj.p.t_return_end_s)["rms_deg"]))
        assert val["within_prediction"]
        assert "validation" in rec.steps_s and "identification" not in rec.steps_s


def _short_plan(ts: float) -> list[Experiment]:
    n = round(0.6 / ts)
    tau = np.concatenate([np.full(n, 20.0), np.full(n, -20.0)])
    return [Experiment("friction", "decoupled", 16384, tau), Experiment("torsion", "clamped", 1 << 24, 4 * tau)]


def test_the_experiments_run_over_the_bus_and_their_log_reads_back(tmp_path, model_dir):
    plan = _short_plan(SETUP.ts_s)
    with SimulatedRobot(SETUP.plant, NODES, SETUP.joints) as robot:
        c = R.Commissioning(robot, _opts(tmp_path, model_dir))
        c.check_drives()
        before = _crcs(robot)
        path = robot.run_experiments(plan, SETUP, tmp_path / "exp", seed=1, noise_nm=0.02, progress=lambda s: None)
        during = _crcs(robot)
        c.restore_after_experiments()
        # the experiments' own block (the calibration encoder, the bench's limits, TRACE on) is
        # volatile: after them every drive boots the block it held before
        assert all(during[n] != before[n] for n in NODES) and _crcs(robot) == before
    desc = load_description(path)
    log = read_log(desc, load_dbc(desc))
    check_segments(desc, log)
    assert count_dropped(log.dropped) == {}
    for seg, ex in zip(desc.experiments, plan):
        samples = segment_samples(desc, seg, log.frames, load_dbc(desc), log.dropped)
        for j in range(2):
            assert samples[j].counts.size == ex.tau_nm.size
            # the drive's TRACE carries the torque it commanded: the experiment's, at the wire's resolution
            np.testing.assert_allclose(samples[j].u_applied_nm[1:], ex.tau_nm[:-1], atol=1e-4)


def _states(robot: SimulatedRobot) -> dict[int, DriverState]:
    net = DriveNetwork(robot.bus(), own_bus=True)
    try:
        return {i.node: i.state for i in net.scan()}
    finally:
        net.close()


def test_a_drive_that_faults_in_an_experiment_stops_the_commissioning_naming_it(tmp_path, monkeypatch):
    plan = _short_plan(SETUP.ts_s)
    monkeypatch.setattr(R, "default_plan", lambda ts, cpr: plan)
    with SimulatedRobot(SETUP.plant, NODES, SETUP.joints) as robot:
        # the drives' speed limit below what the friction experiment reaches: 330 in the experiment
        robot.experiment_limits = {"vel_max_rad_s": 1.0}
        before = _crcs(robot)
        c = R.Commissioning(robot, R.Options(out=tmp_path / "out", draws=2))
        with pytest.raises(CommissionRefused, match=r"experiment 'friction'.*nothing was stored"):
            c.run()
        assert not c.rec.stored and "design" not in c.rec.steps_s
        # torque off and back on their own blocks: no drive left running, none on the experiments' block
        assert all(s == DriverState.PRE_OPERATIONAL for s in _states(robot).values())
        assert _crcs(robot) == before


def test_a_drive_that_leaves_the_bus_mid_experiment_stops_it_with_nothing_stored(tmp_path, monkeypatch):
    plan = _short_plan(SETUP.ts_s)
    plan = [dataclasses.replace(plan[0], tau_nm=np.tile(plan[0].tau_nm, 5))] + plan[1:]
    monkeypatch.setattr(R, "default_plan", lambda ts, cpr: plan)
    with SimulatedRobot(SETUP.plant, NODES, SETUP.joints) as robot:
        before = _crcs(robot)
        # node 2's cable pulled at the friction experiment's 1000th period
        robot.on_cycle = lambda k: robot.drives.silence(2) if k == 1000 else None
        c = R.Commissioning(robot, R.Options(out=tmp_path / "out", draws=2))
        with pytest.raises(CommissionRefused, match=r"experiment 'friction'.*nothing was stored"):
            c.run()
        assert not c.rec.stored
        # the drive still on the bus is stopped and back on its own block
        states = _states(robot)
        assert 2 not in states and states[1] == DriverState.PRE_OPERATIONAL
        net = DriveNetwork(robot.bus(), own_bus=True)
        try:
            assert net.drive(1).heartbeat().param_crc32 == before[1]
        finally:
            net.close()


def test_the_command_line_says_in_one_line_what_is_wrong(capsys, tmp_path):
    assert cli_main(["commission", "--robot", "ur5"]) == 2
    assert "paper's arm" in capsys.readouterr().err
    assert cli_main(["commission", "--nodes", "1"]) == 2
    assert "2 distinct node ids" in capsys.readouterr().err
    assert cli_main(["commission", "--model", "/nonexistent", "--draws", "1"]) == 2
    assert "no plant.toml there" in capsys.readouterr().err
    for argv, what in ((["--hidden", "-1"], "--hidden -1"), (["--payload-kg", "nan"], "--payload-kg nan"),
                       (["--seed", "-3"], "--seed -3")):
        assert cli_main(["commission", *argv]) == 2
        assert what in capsys.readouterr().err
    f = tmp_path / "a-file"
    f.write_text("")
    assert cli_main(["commission", "--out", str(f)]) == 2
    assert "a file is there" in capsys.readouterr().err
