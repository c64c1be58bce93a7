"""One commissioning, step by step (README "Commissioning"): the drives checked, the identification
experiments over the bus and their fit, the gains designed from the identified model, the
robustness verified on dask before anything is written, each drive's block written, STOREd and its
CRC checked in HEARTBEAT (and again after a reset boots it from storage), a validation trajectory
over the bus, and the record of it all (host/commission/report.py writes it).

The steps take the robot as a `target` (host/commission/target.py): its drive-API bus, the
sessions of its bus master, its experiments, the plant of the validation. Nothing here reads the
true plant."""
from __future__ import annotations

import dataclasses
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from host.canbus import wire
from host.canbus.wire import DriverState, NmtCommand
from host.commission import design as D
from host.commission import verify as V
from host.commission.target import SimulatedRobot
from host.control import fw
from host.control.feedforward import FeedForward, compute_feedforward
from host.control.fw import FixedJointController
from host.control.params import PARAM_TABLE, block_crc32
from host.drive import params as P
from host.drive.api import DriveNetwork
from host.drive.errors import DriveError
from host.errors import CommissionFailed, CommissionRefused, ConfigError, IdentificationError, RigError
from host.hil.driver_link import NodeError
from host.hil.session import HilRunFailed, in_process_reference, quantized_setpoints
from host.ident import pipeline
from host.ident.description import load_description
from host.ident.experiments import TORQUE_NOISE_NM, default_plan
from host.loop.closed_loop import setpoints_for
from host.loop.runs import StudySetup, load_setup
from sim_plant.params import PlantParams

Progress = Callable[[str], None]
# what the paper's arm and UR5 are rated to carry at the last link's centre of mass (UR5: its data
# sheet's 5 kg; the paper's arm, whose links are 10 kg each: ours, the same 5 kg)
RATED_PAYLOAD_KG = {"paper2link": 5.0, "ur5": 5.0}
# the block a commissioned drive stores: the core's and the node's defaults for the limits and the
# watchdogs (a lockstep node: the robot's master sends the cycle), TRACE off
STORED_LIMITS: dict[str, float] = {}
MODE = "lockstep"


def paper_arm_prior(robot: str) -> StudySetup:
    """The robot's shipped setup, the model before identification; CommissionRefused for a robot
    the identification is not built for (a URDF robot: it has no plant.toml)."""
    prior = load_setup(robot=robot)
    if prior.plant is None:
        raise CommissionRefused(f"--robot {robot}: the identification's experiments and fit are built for the "
                                "paper's arm's drive model (plant.toml); a URDF robot's are not yet")
    return prior


def model_files(folder: Path) -> tuple[Path, Path]:
    """A previous commissioning's plant.toml and identification.json in `folder`, or ConfigError."""
    files = folder / "plant.toml", folder / "identification.json"
    for f in files:
        if not f.is_file():
            raise ConfigError(f"--model {folder}: no {f.name} there (a folder `flexjoint commission` wrote)")
    return files


@dataclass
class Options:
    robot: str = "paper2link"
    approach: str = "III.DOB"
    out: Path = Path("out/commission")
    payload_kg: float | None = None          # the rated payload (None: RATED_PAYLOAD_KG)
    draws: int = 32                          # the verification's plants within the intervals
    seed: int = 1
    workers: int = 2
    noise_nm: float = TORQUE_NOISE_NM
    model: Path | None = None                # a previous commissioning's folder: its identified model, no experiments
    name: str | None = None                  # the report's folder under `out` (None: the robot's name)

    @property
    def rated_payload_kg(self) -> float:
        return RATED_PAYLOAD_KG.get(self.robot, 0.0) if self.payload_kg is None else self.payload_kg

    @property
    def folder(self) -> Path:
        return self.out / (self.name or self.robot)


@dataclass
class Record:
    """What a commissioning found and did, step by step (metrics.json, REPORT.md)."""
    options: dict
    steps_s: dict[str, float] = field(default_factory=dict)
    drives_before: list[dict] = field(default_factory=list)
    identification: dict = field(default_factory=dict)
    design: list[D.JointDesign] = field(default_factory=list)
    design_notes: list[str] = field(default_factory=list)
    gains: list[dict] = field(default_factory=list)     # what the blocks carry, per joint
    failed_after_store: bool = False
    payload: dict = field(default_factory=dict)
    verdict: V.Verdict | None = None
    stored: dict = field(default_factory=dict)
    validation: dict = field(default_factory=dict)
    refused: list[str] = field(default_factory=list)
    files: dict[str, str] = field(default_factory=dict)


class Commissioning:
    """The steps on `target` with `opts`; `progress` gets a line per step and per experiment."""

    def __init__(self, target: SimulatedRobot, opts: Options, progress: Progress = print) -> None:
        self.target, self.opts, self.say = target, opts, progress
        self.prior = paper_arm_prior(opts.robot)
        self.nodes = target.nodes
        self.rec = Record(options={k: str(v) if isinstance(v, Path) else v for k, v in dataclasses.asdict(opts).items()})
        self.model: StudySetup | None = None
        self.designed: list | None = None         # the blocks design() made (after the model check)
        self.ff: FeedForward | None = None        # the identified model's feed-forward
        self.ident = None
        opts.folder.mkdir(parents=True, exist_ok=True)

    def _timed(self, name: str, fn):
        t0 = time.perf_counter()
        try:
            return fn()
        finally:
            self.rec.steps_s[name] = time.perf_counter() - t0

    # --- 1. the drives ------------------------------------------------------------------------
    def check_drives(self) -> None:
        """Every node answers, none in FAULT, each block's CRC read back equals its HEARTBEAT's."""
        net = DriveNetwork(self.target.bus(), own_bus=True)
        try:
            seen = {i.node: i for i in net.scan()}
            missing = [n for n in self.nodes if n not in seen]
            if missing:
                raise CommissionRefused(f"no drive answers at node(s) {missing} (the bus has {sorted(seen)})")
            for n in self.nodes:
                i = seen[n]
                self.rec.drives_before.append({"node": n, "state": i.state.name, "error_code": i.error_code,
                                               "error_name": i.error_name, "param_crc32": f"0x{i.param_crc32:08X}"})
                self.say(f"  {i.line()}")
            faulted = [seen[n] for n in self.nodes if seen[n].state == DriverState.FAULT]
            if faulted:
                why = tuple(f"node {i.node} is in FAULT {i.error_code} {i.error_name}" for i in faulted)
                raise CommissionRefused("a drive is in FAULT: clear it (flexjoint drive clear-fault) and find out why "
                                        "before commissioning: " + "; ".join(why), why)
            busy = [seen[n] for n in self.nodes if seen[n].state != DriverState.PRE_OPERATIONAL]
            if busy:
                why = tuple(f"node {i.node} is {i.state.name}" for i in busy)
                raise CommissionRefused("a drive is not PRE_OPERATIONAL (another master running it?): stop it first: "
                                        + "; ".join(why), why)
            for n in self.nodes:
                crc = net.drive(n).check_crc()
                self.say(f"  node {n}: parameter block read back, CRC 0x{crc:08X} as its HEARTBEAT says")
        except DriveError as e:
            raise CommissionRefused(f"the drive check failed: {e}", (str(e).splitlines()[0],)) from e
        finally:
            net.close()

    def stop_all(self) -> None:
        """NMT STOP to every drive, each waited for at most a second: after a step failed, no drive
        is left running on its last torque. Best effort: what does not answer is logged."""
        net = DriveNetwork(self.target.bus(), own_bus=True)
        try:
            for n in self.nodes:
                net.send(wire.Nmt(NmtCommand.STOP, n))
            for n in self.nodes:
                try:
                    net.drive(n).wait_state(DriverState.PRE_OPERATIONAL, timeout_s=1.0)
                except DriveError as e:
                    self.say(f"  node {n}: after NMT STOP: {e}")
        finally:
            net.close()

    def restore_after_experiments(self) -> None:
        """The experiments configured every drive with their own volatile block (the calibration
        encoder's counts, the bench's limits, TRACE on): RESET_NODE boots each from its storage
        again, which must give the block it held before (drives_before)."""
        net = DriveNetwork(self.target.bus(), own_bus=True)
        try:
            for n, before in zip(self.nodes, self.rec.drives_before):
                d = net.drive(n)
                d.nmt(NmtCommand.RESET_NODE, timeout_s=5.0)
                crc = f"0x{d.heartbeat().param_crc32:08X}"
                if crc != before["param_crc32"]:
                    raise CommissionRefused(f"node {n}: after the experiments RESET_NODE boots a block of CRC {crc}, "
                                            f"not the {before['param_crc32']} it held before")
            self.say(f"  the drives reset to their stored blocks after the experiments "
                     f"({', '.join(b['param_crc32'] for b in self.rec.drives_before)})")
        except DriveError as e:
            raise CommissionRefused(f"resetting the drives after the experiments failed: {e}",
                                    (str(e).splitlines()[0],)) from e
        finally:
            net.close()

    # --- 2. identification --------------------------------------------------------------------
    def identify(self) -> PlantParams:
        folder = self.opts.folder / "identification"
        plan = default_plan(self.prior.ts_s, self.prior.plant.encoder.counts_per_rev)
        self.say(f"identification: {len(plan)} experiments over the bus ({', '.join(e.name for e in plan)})")
        t0 = time.perf_counter()
        try:
            desc_path = self.target.run_experiments(plan, self.prior, folder / "experiments", self.opts.seed,
                                                    self.opts.noise_nm, self.say)
        except (RigError, DriveError, NodeError, TimeoutError) as e:
            self.stop_all()
            try:
                self.restore_after_experiments()
            except CommissionRefused as r:              # a drive that left the bus does not answer
                self.say(f"  {r}")
            raise CommissionRefused(f"the identification stopped: {str(e).splitlines()[0]}; nothing was stored",
                                    (str(e).splitlines()[0],)) from e
        self.restore_after_experiments()
        t_exp = time.perf_counter() - t0
        desc = load_description(desc_path)
        try:
            # forkserver: this process runs the drives' and the recorder's threads, which a fork
            # would copy mid-call into the fit's workers
            self.ident = pipeline.identify(desc, self.prior.plant, workers=self.opts.workers, progress=self.say,
                                           start_method="forkserver")
        except IdentificationError as e:
            raise CommissionRefused(f"the identification's fit refused the log: {e}; nothing was stored",
                                    (str(e).splitlines()[0],)) from e
        plant_toml = self.opts.folder / "plant.toml"
        ip, missing = pipeline.write_identified_plant(
            plant_toml, self.prior.plant, self.ident,
            f"Identified by `flexjoint commission --robot {self.opts.robot}` ({desc.log.name}).\n")
        for r in missing:
            if r.source == "prior":
                self.say(f"  {r.text()}")
        self.rec.files["plant_toml"] = str(plant_toml)
        values, hw = {}, {}
        for j, jf in self.ident.fits.items():
            tor = jf.torsion[jf.torsion_source]
            for res in (jf.friction, tor):
                for n in res.names:
                    values.setdefault(n, {})[j] = {"value": res.value[n], "ci95": list(res.ci95[n]),
                                                   "ci95_rel_halfwidth": res.rel_halfwidth[n]}
                    hw[n] = max(hw.get(n, 0.0), res.rel_halfwidth[n])
        prior_names = {r.name for r in missing if r.source == "prior"}
        self.rec.identification = {
            "experiments_wall_s": t_exp, "fit_wall_s": self.ident.wall_s, "log": str(desc.log),
            "frames_judged": self.ident.log.checked if self.ident.log else None,
            "values": values, "halfwidth_rel": {n: v for n, v in hw.items() if n not in prior_names},
            "not_identified": [r.text() for r in missing]}
        path = self.opts.folder / "identification.json"
        path.write_text(json.dumps(self.rec.identification, indent=1))
        self.rec.files["identification_json"] = str(path)
        return ip

    def use_model(self, folder: Path) -> None:
        """The identified model of a previous commissioning (its plant.toml and identification.json,
        the intervals the verification draws from) instead of the experiments."""
        plant_toml, ident_json = model_files(folder)
        try:
            self.rec.identification = json.loads(ident_json.read_text()) | {"from": str(folder)}
            hw = self.rec.identification["halfwidth_rel"]
        except (json.JSONDecodeError, KeyError, TypeError) as e:
            raise ConfigError(f"--model {folder}: {ident_json.name} has no halfwidth_rel ({e})") from None
        if not isinstance(hw, dict) or not all(isinstance(v, (int, float)) and math.isfinite(v) and v >= 0
                                               for v in hw.values()):
            raise ConfigError(f"--model {folder}: {ident_json.name}: halfwidth_rel must map names to numbers >= 0")
        self.rec.files["plant_toml"] = str(plant_toml)
        self.say(f"identification: the model of {folder} (no experiments)")

    # --- 3. design ----------------------------------------------------------------------------
    def design(self, approach: str) -> tuple[list, FeedForward]:
        """The designed blocks of `approach` and the feed-forward of the identified model (it reads
        the drivers' model, not their gains: the same for the designed blocks as for the prior's)."""
        self.designed = self.ff = None
        self.model = load_setup(robot=self.opts.robot, plant_toml=self.rec.files["plant_toml"])
        ff = compute_feedforward(self.model.traj, self.model.robot, self.model.joints, self.model.ts_s)
        self.rec.design = D.design(self.model.robot, self.model.joints, ff.q_r)
        for d in self.rec.design:
            for line in d.derivation():
                self.say(f"  {line}")
        joints = D.designed_joints(self.model.joints, self.rec.design, approach)
        for jp in joints:
            fw.load_config(jp, limits=STORED_LIMITS)          # the core takes the block, or ParamError names why
        joints, notes = V.settle_on_model(approach, ff, self.model.plant, joints, self.model.traj.p.t_return_end_s)
        self.rec.design_notes = notes
        self.rec.gains = [gains_of(jp) for jp in joints]
        for line in notes:
            self.say(f"  {line}")
        self.designed, self.ff = joints, ff
        return joints, ff

    # --- 4. verification ----------------------------------------------------------------------
    def verify(self, approach: str, joints, ff: FeedForward) -> V.Verdict:
        rated = self.opts.rated_payload_kg
        feasible, peaks = V.feasible_payload_kg(approach, self.model.traj, self.model.robot, joints, self.model.ts_s,
                                                rated)
        self.rec.payload = {"rated_kg": rated, "feasible_kg": feasible, "peak_share_of_tau_max_at_rated": peaks}
        if feasible < rated:
            j = int(np.argmax(peaks))
            why = (f"the rated payload of {rated:g} kg needs {100 * peaks[j]:.0f} % of joint {j + 1}'s tau_max in the "
                   f"feed-forward alone on this trajectory (at most {100 * V.FEASIBLE_TORQUE_SHARE:.0f} %): "
                   f"{feasible:.2f} kg is the most it carries there (--payload-kg)")
            self.rec.refused = [why]
            raise CommissionRefused(f"the robustness verification for {approach} cannot hold {rated:g} kg: nothing was "
                                    "written to the drives", (why,))
        pts = V.points(self.rec.identification["halfwidth_rel"], self.opts.rated_payload_kg, self.opts.draws,
                       self.opts.seed, n_joints=len(self.nodes))
        kinds = {k: sum(p.kind == k for p in pts) for k in ("interval", "band", "corner", "payload", "stress")}
        self.say(f"verification: {len(pts)} plants around the identified model on dask ({self.opts.workers} workers): "
                 f"{kinds['interval']} within the intervals +-{100 * V.MARGIN_REL:.0f} % with a payload up to "
                 f"{self.opts.rated_payload_kg:g} kg and {kinds['band']} without, {kinds['corner']} corners at +-{100 * V.CORNER_REL:.0f} %, "
                 f"{kinds['payload']} payloads, {kinds['stress']} corners with the payload (reported, not judged)")
        v = V.verify(approach, ff, self.model.plant, joints, self.model.traj.p.t_return_end_s, pts,
                     workers=self.opts.workers, progress=self.say)
        self.rec.verdict = v
        self.say(f"  nominal {v.nominal_rms_deg:.4f} deg; predicted worst within the intervals "
                 f"{v.worst_interval_rms_deg:.4f} deg; corners {v.worst_corner_rms_deg:.4f} deg; payload "
                 f"{v.worst_payload_rms_deg:.4f} deg: {v.ratio:.2f}x the nominal: {'PASSED' if v.passed else 'FAILED'}"
                 + (f" (corners with the payload: {v.worst_stress_rms_deg:.4f} deg)"
                    if math.isfinite(v.worst_stress_rms_deg) else ""))
        return v

    # --- 5. write, STORE, CRC -----------------------------------------------------------------
    def store(self, approach: str, joints) -> None:
        ffi, _ = fw.load_library()
        net = DriveNetwork(self.target.bus(), own_bus=True)
        try:
            for n, jp in zip(self.nodes, joints):
                values = fw.block_values(fw.params_to_c(ffi, jp, STORED_LIMITS, node_mode=MODE))
                want = block_crc32(values)
                drive = net.drive(n)
                if drive.state != DriverState.PRE_OPERATIONAL:
                    drive.nmt(NmtCommand.STOP)
                drive.load({p.name: v for p, v in zip(PARAM_TABLE, values)})
                stored = drive.store()
                hb = drive.heartbeat().param_crc32
                if not stored == hb == want:
                    raise DriveError(n, f"STORE answered CRC 0x{stored:08X}, HEARTBEAT says 0x{hb:08X}, the block "
                                        f"written has 0x{want:08X}")
                # a reset boots the block from storage: the CRC it reports then is what storage holds
                drive.nmt(NmtCommand.RESET_NODE, timeout_s=5.0)
                booted = drive.heartbeat().param_crc32
                if booted != want:
                    raise DriveError(n, f"after RESET_NODE it boots a block of CRC 0x{booted:08X}, not the "
                                        f"0x{want:08X} stored")
                self.rec.stored[str(n)] = {"crc32": f"0x{want:08X}", "store_answer": f"0x{stored:08X}",
                                           "heartbeat_after_store": f"0x{hb:08X}",
                                           "heartbeat_after_reset": f"0x{booted:08X}"}
                self.say(f"  node {n}: {len(values)} parameters written, STOREd, CRC 0x{want:08X} in HEARTBEAT, "
                         "and again after RESET_NODE booted it from storage")
                path = self.opts.folder / f"node{n}.toml"
                path.write_text(drive_file_text(values, n, self.opts.robot, approach))
                self.rec.files[f"node{n}"] = str(path)
        except DriveError as e:
            stored = tuple(int(n) for n in self.rec.stored)
            why = (str(e).splitlines()[0],)
            if not stored:
                raise CommissionRefused(f"writing the drives failed, none was stored: {why[0]}", why) from e
            raise CommissionFailed(f"writing the drives failed after node(s) {', '.join(map(str, stored))} stored the "
                                   f"new block: {why[0]}", why, stored) from e
        finally:
            net.close()

    # --- 6. validation ------------------------------------------------------------------------
    def validate(self, approach: str, joints, ff: FeedForward) -> dict:
        setup = dataclasses.replace(self.model, joints=joints)
        sp = quantized_setpoints(setpoints_for(approach, ff))
        session = self.target.session(setup, self.say, limits=STORED_LIMITS,
                                      plant_factory=self.target.validation_plant(joints, self.model.traj))
        stored = tuple(int(n) for n in self.rec.stored)
        try:
            # the drives hold the stored block: START checks their CRC against the block of `joints`
            session.nmt(NmtCommand.START, DriverState.OPERATIONAL)
            run = session.run(approach, ff, sp)
            session.nmt(NmtCommand.STOP, DriverState.PRE_OPERATIONAL)
        except (HilRunFailed, RigError, DriveError, NodeError, TimeoutError) as e:
            self.stop_all()
            why = (str(e).splitlines()[0],)
            raise CommissionFailed(f"the validation trajectory stopped: {why[0]} (the drives hold the stored block)",
                                   why, stored) from e
        t_final = self.model.traj.p.t_return_end_s
        m = run.result.metrics(t_final)
        measured = float(max(m["rms_deg"]))
        # the prediction on the nominal model (the identified one as the plant): bit for bit what
        # the drives would do on it
        pred = in_process_reference(approach, ff, dataclasses.replace(self.model, joints=joints), sp,
                                    FixedJointController)
        lo, hi = self.rec.verdict.band_deg
        inside = lo <= measured <= hi
        self.rec.validation = {
            "measured_rms_deg": measured, "measured_rms_deg_per_joint": [float(v) for v in m["rms_deg"]],
            "measured_max_deg": float(max(m["max_deg"])), "predicted_nominal_rms_deg": float(max(pred.metrics(t_final)["rms_deg"])),
            "predicted_band_deg": [lo, hi], "within_prediction": inside, "cycles_per_s": run.cycles_per_s,
            "t_s": run.result.t_s, "link_error_deg": run.result.link_error_deg,
            "predicted_link_error_deg": pred.link_error_deg}
        self.say(f"  measured link RMS {measured:.4f} deg (worst joint) against the predicted {lo:.4f}-{hi:.4f} deg: "
                 f"{'within' if inside else 'OUTSIDE'} the prediction ({run.cycles_per_s:.0f} cycles/s over the bus)")
        return self.rec.validation

    # --- all of it ----------------------------------------------------------------------------
    def commission(self, approach: str) -> Record:
        """Design, verification, STORE and validation of `approach` on the model identified (or
        given) before. CommissionRefused when the verification fails: nothing is written then."""
        self.say(f"design of {approach} (from the identified model):")
        try:
            joints, ff = self._timed("design", lambda: self.design(approach))
        except (fw.FirmwareError, ConfigError) as e:
            raise CommissionRefused(f"the designed block is refused: {str(e).splitlines()[0]}; nothing was written",
                                    (str(e).splitlines()[0],)) from e
        v = self._timed("verification", lambda: self.verify(approach, joints, ff))
        if not v.passed:
            self.rec.refused = list(v.reasons)
            raise CommissionRefused(f"the robustness verification failed for {approach}: nothing was "
                                    "written to the drives", v.reasons)
        self.say("store:")
        self._timed("store", lambda: self.store(approach, joints))
        self.say("validation over the bus:")
        val = self._timed("validation", lambda: self.validate(approach, joints, ff))
        if not val["within_prediction"]:
            lo, hi = val["predicted_band_deg"]
            why = (f"the validation's link RMS error {val['measured_rms_deg']:.4f} deg is outside the predicted "
                   f"{lo:.4f}-{hi:.4f} deg: the identified model does not predict this robot",)
            raise CommissionFailed(f"the validation failed for {approach} (the drives hold the stored block)", why,
                                   tuple(int(n) for n in self.rec.stored))
        return self.rec

    def run(self) -> Record:
        """Every step in order; CommissionRefused (after the record is complete up to there) when
        one refuses. Nothing is stored unless the verification passed."""
        self.say(f"commission {self.opts.robot}: drives {', '.join(map(str, self.nodes))}, approach {self.opts.approach}")
        self.say("drives:")
        self._timed("check_drives", self.check_drives)
        if self.opts.model is not None:
            self.use_model(self.opts.model)
        else:
            self._timed("identification", self.identify)
        return self.commission(self.opts.approach)


def gains_of(jp) -> dict:
    return {"kp_nm_per_rad": jp.kp_nm_per_rad, "kd_nms_per_rad": jp.kd_nms_per_rad, "l_per_s": jp.l_per_s,
            "vel_bw_rad_s": jp.vel_bw_rad_s, "dob_bw_rad_s": jp.dob_bw_rad_s, "dob_l_per_s": jp.dob_l_per_s}


def drive_file_text(values: list[int], node: int, robot: str, approach: str) -> str:
    """The stored block as a `flexjoint drive load` file (host.drive.params' format: every parameter
    with its unit and range)."""
    return P.dump_text({p.name: P.ParamValue(p, v) for p, v in zip(PARAM_TABLE, values)},
                       f"node {node} of {robot}, commissioned for {approach} by `flexjoint commission`\n"
                       f"the block STOREd: CRC-32 0x{block_crc32(values):08X}")
