"""`make figures`: the paper's study in-process with the float controllers, to out/paper/."""
from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Callable

import numpy as np

from host.study import figures, report, rootlocus
from host.study.report_notes import notes
from host.loop.closed_loop import PAPER_CONFIGS
from host.loop.runs import (StudySetup, feedforward_for, free_fall_metrics, load_setup, run_configs,
                        run_free_fall, run_metrics, variant_label, vs_torsion_rms_err_deg)

Progress = Callable[[str], None]
DEFAULT_VARIANT = ("equal", "rad")
VARIANTS = (("equal", "rad"), ("equal", "deg"), ("half", "rad"), ("half", "deg"))


def large_motion_end_s(ff, threshold_rad_s: float = 0.1) -> list[float]:
    """Last time each motor moved faster than threshold: when the 'large displacement' stops."""
    out = []
    for j in range(ff.dtheta_rad_s.shape[1]):
        idx = np.nonzero(np.abs(ff.dtheta_rad_s[:, j]) > threshold_rad_s)[0]
        out.append(float(ff.t_s[idx[-1]]) if idx.size else 0.0)
    return out


def study_metrics(setup: StudySetup, runs, ffall, ff=None) -> dict:
    t_final = setup.traj.p.t_return_end_s
    m = {"runs": run_metrics(runs, t_final)}
    if ff is not None and "I.full" in runs:
        # how well Control I's transformation (5) predicts the torsion the plant really has
        err = runs["I.full"].torsion_deg - ff.torsion_r_deg
        m["I.full_torsion_vs_transform_rms_deg"] = np.sqrt(np.mean(err**2, axis=0)).tolist()
    rl = rootlocus.root_locus(setup.joints[0], setup.robot)
    m["root_locus"] = {"kp_stable_max_nm_per_rad": rootlocus.stable_kp_limit(rl),
                       "kp_swept_nm_per_rad": list(rl["kp_range"]),
                       "kp_used_nm_per_rad": setup.joints[0].kp_nm_per_rad}
    if ffall is not None:
        m["free_fall"] = free_fall_metrics(ffall, setup.robot.encoder.counts_per_rev)
        m["free_fall"]["large_motion_end_s"] = large_motion_end_s(ffall)
        th = np.degrees(ffall.theta_rad)
        m["free_fall"]["excursion_deg"] = (th.max(axis=0) - th.min(axis=0)).tolist()
    vs = runs.get("II.FF+PD+VS")
    if vs is not None:
        m["vs_torsion_rms_err_deg"] = vs_torsion_rms_err_deg(vs)
        m["torsion_rms_deg_II.FF+PD+VS"] = np.sqrt(np.mean(vs.torsion_deg**2, axis=0)).tolist()
    return m


def run(out_dir: Path, free_fall_s: float = 900.0, progress: Progress = print) -> dict:
    out_dir.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    metrics_by_variant: dict[str, dict] = {}
    free_falls: dict[str, object] = {}
    default_runs = default_setup = None
    for mass, gains in VARIANTS:
        label = variant_label(mass, gains)
        progress(f"[{time.perf_counter() - t_start:6.1f} s] {label}: feed-forward and 6 closed-loop runs")
        setup = load_setup(mass_convention=mass, gain_unit=gains)
        ff = feedforward_for(setup)
        runs = run_configs(setup, list(PAPER_CONFIGS), ff=ff, progress=progress)
        if mass not in free_falls:
            progress(f"[{time.perf_counter() - t_start:6.1f} s] {label}: free fall, {free_fall_s:.0f} s simulated")
            free_falls[mass] = run_free_fall(setup, t_end_s=free_fall_s)
        m = study_metrics(setup, runs, free_falls[mass], ff)
        m["variant"] = label
        metrics_by_variant[label] = m
        if (mass, gains) == DEFAULT_VARIANT:
            default_runs, default_setup = runs, setup

    assert default_runs is not None and default_setup is not None
    metrics = dict(metrics_by_variant[variant_label(*DEFAULT_VARIANT)])
    metrics["variants"] = {k: {kk: vv for kk, vv in v.items() if kk != "variants"}
                           for k, v in metrics_by_variant.items()}
    (out_dir / "metrics.json").write_text(json.dumps(metrics, indent=2))

    progress(f"[{time.perf_counter() - t_start:6.1f} s] figures")
    s, j0 = default_setup, default_setup.joints[0]
    figures.fig2_root_locus(j0, s.robot, out_dir)
    figures.fig4_nonlinear_curves(j0, s.robot, out_dir)
    figures.fig5_free_fall(free_falls[DEFAULT_VARIANT[0]], out_dir)
    figures.fig6_trajectory(s.traj, s.plant.links.length_m, out_dir)
    figures.fig_errors(default_runs, ["I.FF", "I.FF+PD", "I.full"], "Fig. 7: Control I, link position error",
                       "fig7_control1_error.png", out_dir)
    figures.fig8_virtual_sensor(default_runs["II.FF+PD+VS"], out_dir)
    figures.fig_errors(default_runs, ["II.FF", "II.FF+PD", "II.FF+PD+VS"],
                       "Fig. 9: Control II, link position error", "fig9_control2_error.png", out_dir)
    figures.fig_sensitivity({k: v["runs"] for k, v in metrics_by_variant.items()}, out_dir)
    (out_dir / "REPORT.md").write_text(report.render(metrics, metrics_by_variant, notes(metrics, s)))
    progress(f"[{time.perf_counter() - t_start:6.1f} s] wrote {out_dir}/metrics.json, REPORT.md and figures")
    return metrics

