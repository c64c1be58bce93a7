"""Figures 2, 4-9 of the paper, redrawn from this project's own runs (PNG, matplotlib Agg)."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from host.study import rootlocus  # noqa: E402
from host.control.friction import friction_nm
from host.control.params import JointControlParams  # noqa: E402
from host.loop.closed_loop import RunResult  # noqa: E402
from host.control.trajectory import Trajectory, cartesian_xz  # noqa: E402
from sim_plant import hysteresis  # noqa: E402
from sim_plant.robot import Robot  # noqa: E402
from sim_plant.plant import FreeFallResult  # noqa: E402

JOINTS = ("1st joint", "2nd joint")


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def fig2_root_locus(joint: JointControlParams, robot: Robot, out: Path) -> Path:
    rl = rootlocus.root_locus(joint, robot)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    for ax, key, title in ((axes[0], "derived", "derived from (18)-(22)"),
                           (axes[1], "printed", "eq. (25) as printed")):
        roots = rl[key]["roots"]
        for i in range(roots.shape[1]):
            ax.plot(roots[:, i].real, roots[:, i].imag, ".", ms=2)
        p, z = rl["nominal_poles"], rl["nominal_zeros"]
        ax.plot(p.real, p.imag, "kx", ms=9, label="poles of nominal plant (18)-(19)")
        ax.plot(z.real, z.imag, "ko", mfc="none", ms=9, label="zeros of nominal plant")
        ax.axvline(0, color="0.6", lw=0.8)
        ax.set_xlabel("Re s (1/s)")
        ax.set_ylabel("Im s (1/s)")
        ax.set_title(f"Root locus in Kp = {rl['kp_range'][0]:g}..{rl['kp_range'][1]:g} Nm/rad, {title}",
                     fontsize=9)
        ax.legend(fontsize=7, loc="lower left")
    return _save(fig, out / "fig2_root_locus.png")


def fig4_nonlinear_curves(joint: JointControlParams, robot: Robot, out: Path) -> Path:
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    w = np.linspace(-3, 3, 4001)
    a.plot(w, [friction_nm(joint, v) for v in w])
    a.set_xlabel("dtheta (rad/s)")
    a.set_ylabel("f (Nm)")
    a.set_title("(a) Stribeck friction, eqs. (3)-(4)", fontsize=9)
    a.grid(alpha=0.3)
    # A decaying torsion oscillation shows the major loop and nested minor loops.
    t = np.linspace(0, 6, 60001)
    torsion = 0.12 * np.exp(-0.25 * t) * np.sin(2 * np.pi * t) + 0.02 * np.sin(2 * np.pi * 7 * t) * (t > 3)
    x = hysteresis.x_along_path(torsion, 0.0, float(robot.joint.psi[0]), float(robot.joint.xi[0]),
                                float(robot.joint.eta[0]))
    jp = robot.joint
    tau = (jp.weight[0] * hysteresis.alpha_nm(torsion, jp.k1_nm_per_deg[0], jp.k3_nm_per_deg3[0])
           + (1 - jp.weight[0]) * hysteresis.beta_nm(x, jp.k1_nm_per_deg[0], jp.k3_nm_per_deg3[0]))
    b.plot(torsion, tau, lw=0.8)
    b.set_xlabel("Delta (deg)")
    b.set_ylabel("tau (Nm)")
    b.set_title("(b) torsion-torque hysteresis, eqs. (14)-(16), D = 0", fontsize=9)
    b.grid(alpha=0.3)
    return _save(fig, out / "fig4_friction_hysteresis.png")


def fig5_free_fall(ff: FreeFallResult, out: Path) -> Path:
    fig, axes = plt.subplots(4, 2, figsize=(10, 12))
    t = np.maximum(ff.t_s, 1e-3)
    th = np.degrees(ff.theta_rad)
    for j in range(2):
        ax = axes[0, j]
        ax.semilogx(t, th[:, j])
        ax.set_title(f"({'ae'[j]}) motor position, {JOINTS[j]}", fontsize=9)
        ax.set_ylabel("theta (deg)")
        ax = axes[1, j]
        ax.semilogx(t, ff.torsion_deg[:, j])
        ax.set_title(f"({'bf'[j]}) joint torsion", fontsize=9)
        ax.set_ylabel("Delta (deg)")
        for ax in axes[:2, j]:
            ax.set_xlabel("t (s), log scale")
            ax.grid(alpha=0.3, which="both")
        ax = axes[2, j]
        ax.plot(th[:, j], ff.dtheta_rad_s[:, j], lw=0.8)
        ax.set_title(f"({'cg'[j]}) state trajectory", fontsize=9)
        ax = axes[3, j]
        late = ff.t_s > 5.0
        ax.plot(th[late, j], ff.dtheta_rad_s[late, j], lw=0.8)
        ax.set_title(f"({'dh'[j]}) zoom-in after t = 5 s (slow relaxation)", fontsize=9)
        for ax in axes[2:, j]:
            ax.set_xlabel("theta (deg)")
            ax.set_ylabel("dtheta (rad/s)")
            ax.grid(alpha=0.3)
    fig.suptitle(f"Free fall from theta = [0, 0] deg, {ff.t_s[-1]:.0f} s", fontsize=10)
    return _save(fig, out / "fig5_free_fall.png")


def fig6_trajectory(traj: Trajectory, link_length_m: float, out: Path) -> Path:
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    t, d = traj.sample(1e-3)
    a.plot(t, np.degrees(d[0][:, 0]), label="q1,r")
    a.plot(t, np.degrees(d[0][:, 1]), label="q2,r")
    a.set_xlabel("t (s)")
    a.set_ylabel("deg")
    a.set_title("(a) joint space", fontsize=9)
    a.legend(fontsize=8)
    a.grid(alpha=0.3)
    for k in range(0, t.size, 100):
        q = d[0][k]
        x1, z1 = link_length_m * np.cos(q[0]), link_length_m * np.sin(q[0])
        x2, z2 = cartesian_xz(q, link_length_m)
        b.plot([0, x1, x2], [0, z1, z2], "-", color=plt.cm.viridis(k / t.size), lw=0.8)
    b.set_aspect("equal")
    b.set_xlabel("X (m)")
    b.set_ylabel("Z (m)")
    b.set_title("(b) Cartesian space, every 0.1 s (colour: time)", fontsize=9)
    return _save(fig, out / "fig6_trajectory.png")


def fig_errors(runs: dict[str, RunResult], configs: list[str], title: str, name: str, out: Path) -> Path:
    fig, axes = plt.subplots(2, 1, figsize=(10, 7), sharex=True)
    for j, ax in enumerate(axes):
        for c in configs:
            r = runs[c]
            ax.plot(r.t_s, r.link_error_deg[:, j], lw=0.9, label=c)
        ax.set_ylabel("q_r - q (deg)")
        ax.set_title(f"({'ab'[j]}) {JOINTS[j]}", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    axes[-1].set_xlabel("t (s)")
    fig.suptitle(title, fontsize=10)
    return _save(fig, out / name)


def fig8_virtual_sensor(run: RunResult, out: Path) -> Path:
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    a.plot(run.torsion_deg[:, 0], run.joint_torque_nm[:, 0], lw=0.7)
    a.set_xlabel("Delta (deg)")
    a.set_ylabel("tau (Nm)")
    a.set_title("(a) torsion-torque portrait, 1st joint (plant)", fontsize=9)
    a.grid(alpha=0.3)
    b.plot(run.t_s, run.torsion_deg[:, 0], label="plant")
    b.plot(run.t_s, run.torsion_est_deg[:, 0], lw=0.7, label="virtual sensor")
    b.set_xlabel("t (s)")
    b.set_ylabel("Delta (deg)")
    b.set_title(f"(b) plant torsion vs VS prediction ({run.config})", fontsize=9)
    b.legend(fontsize=8)
    b.grid(alpha=0.3)
    return _save(fig, out / "fig8_virtual_sensor.png")


def fig_sensitivity(table: dict[str, dict[str, dict]], out: Path) -> Path:
    """RMS link error of joint 1 and 2 per configuration, per reading of the ambiguous choices."""
    variants = list(table)
    configs = list(next(iter(table.values())))
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    width = 0.8 / len(variants)
    x = np.arange(len(configs))
    for j, ax in enumerate(axes):
        for i, v in enumerate(variants):
            vals = [table[v][c]["rms_deg"][j] for c in configs]
            ax.bar(x + i * width, vals, width, label=v)
        ax.set_xticks(x + 0.4 - width / 2, configs, rotation=20, fontsize=8)
        ax.set_yscale("log")
        ax.set_ylabel("RMS link error (deg)")
        ax.set_title(JOINTS[j], fontsize=9)
        ax.grid(alpha=0.3, axis="y")
    axes[0].legend(fontsize=7)
    return _save(fig, out / "sensitivity.png")
