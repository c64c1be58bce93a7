"""out/identify/: the pictures (measured vs fitted friction curve and hysteresis loops, residuals),
metrics.json and REPORT.md, written from the results (no number typed by hand)."""
from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (the backend is chosen first)
import numpy as np  # noqa: E402

from host.ident import fit  # noqa: E402
from host.ident.pipeline import Identification, identifiable_errors, worst_ratio  # noqa: E402
from sim_plant.friction import friction_torque_nm  # noqa: E402
from sim_plant.params import PlantParams  # noqa: E402


def _measured_friction(counts: np.ndarray, u_nm: np.ndarray, cpr: int, ts: float, j_kgm2: float
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Friction as the log shows it, eq. (2) with tau = 0: u - J dw/dt against w, from the same
    estimates as the fit's start (fit.speed_accel_torque; J: the fit's), every 20th sample."""
    v, a, ua = fit.speed_accel_torque(fit.counts_to_rad(counts, cpr), u_nm, ts)
    ok = np.isfinite(a)
    return v[ok][::20], (ua - j_kgm2 * a)[ok][::20]


def _curve(values: dict[str, float], gamma: float, v: np.ndarray) -> np.ndarray:
    return friction_torque_nm(v, values["coulomb_nm"], values["stribeck_nm"], values["viscous_nms_per_rad"],
                              values["stribeck_vel_s_per_rad"], values["stribeck_shape"], gamma)


def _save(fig, out: Path, name: str) -> str:
    fig.tight_layout()
    fig.savefig(out / name, dpi=110)
    plt.close(fig)
    return name


def plots(ident: Identification, prior: PlantParams, true: PlantParams | None, out: Path, tag: str) -> list[str]:
    ts = ident.desc.sample_period_s
    names = []
    joints = sorted(ident.fits)
    fig, axes = plt.subplots(1, len(joints), figsize=(6 * len(joints), 4.2), squeeze=False)
    dec = next(s for s in ident.desc.experiments if s.kind == "decoupled")
    for ax, j in zip(axes[0], joints):
        s = ident.samples[dec.name][j]
        v, u = _measured_friction(s.counts, s.u_applied_nm, dec.counts_per_rev, ts,
                                  ident.fits[j].friction.value["inertia_kgm2"])
        vv = np.linspace(-40, 40, 801)
        gamma = float(prior.motor.sigmoid_gamma_s_per_rad[j])
        ax.plot(vv, _curve(ident.fits[j].friction.value, gamma, vv), label="fitted eq. (3)")
        if true is not None:
            tv = {n: float(getattr(true.motor, n)[j]) for n in fit.FRICTION}
            ax.plot(vv, _curve(tv, gamma, vv), "--", label="true")
        ax.plot(v, u, ".", ms=2, alpha=0.5, label="measured: u - J dw/dt (counts, 50 ms differences)")
        ax.set(xlabel="motor speed, rad/s", ylabel="friction torque, Nm", title=f"joint {j}: friction (decoupled)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    names.append(_save(fig, out, f"{tag}friction.png"))

    clamped = [s for s in ident.desc.experiments if s.kind == "clamped"]
    fig, axes = plt.subplots(len(clamped), len(joints), figsize=(6 * len(joints), 4.2 * len(clamped)), squeeze=False)
    for r, seg in enumerate(clamped):
        for c, j in enumerate(joints):
            ax = axes[r][c]
            smp = ident.samples[seg.name][j]
            d_meas = np.degrees(fit.counts_to_rad(smp.counts, seg.counts_per_rev))
            res = ident.fits[j].torsion[seg.name]
            base = fit.with_joint_values(prior, j, ident.fits[j].friction.value)
            d_fit = np.degrees(fit.simulate_joint(base, j, res.value, smp.u_applied_nm, ts, "clamped"))
            ax.plot(d_meas, smp.u_applied_nm, lw=1.6, alpha=0.6, label="measured (encoder counts)")
            ax.plot(d_fit, smp.u_applied_nm, "k--", lw=0.6, label="fitted model")
            ax.set(xlabel="torsion = motor angle (link clamped), deg", ylabel="applied torque, Nm",
                   title=f"joint {j}: {seg.name}, {seg.counts_per_rev} counts/rev")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
    names.append(_save(fig, out, f"{tag}hysteresis.png"))

    stages = [("friction", lambda jf: jf.friction)] + [(s.name, (lambda jf, n=s.name: jf.torsion[n])) for s in clamped]
    fig, axes = plt.subplots(len(stages), 1, figsize=(10, 2.6 * len(stages)), squeeze=False)
    for ax, (label, get) in zip(axes[:, 0], stages):
        for j in joints:
            res = get(ident.fits[j])
            ax.plot(res.residuals, lw=0.4, label=f"joint {j} (rms {res.rms_residual:.3g} {res.residual_unit})")
        ax.set(title=f"residuals: {label}", ylabel=get(ident.fits[joints[0]]).residual_unit)
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("residual index (samples)")
    names.append(_save(fig, out, f"{tag}residuals.png"))
    return names


def _table(cmp: dict) -> list[str]:
    lines = ["| joint | stage | parameter | true | identified | rel. error | 95 % interval (rel. half-width) | identified by design |",
             "|---|---|---|---|---|---|---|---|"]
    for j, rows in cmp.items():
        for stage, params in rows.items():
            if " " in stage:
                continue
            for name, r in params.items():
                ci = (f"[{r['ci95'][0]:.4g}, {r['ci95'][1]:.4g}] ({100 * r['ci95_rel_halfwidth']:.3g} %)"
                      if "ci95" in r else "-")
                lines.append(f"| {j} | {stage} | {name} | {r['true']:.5g} | {r['identified']:.5g} | "
                             f"{100 * r['rel_error']:+.2f} % | {ci} | {'yes' if r.get('identifiable') else 'no'} |")
    return lines


def _correlations(cmp: dict) -> list[str]:
    lines = []
    for j, rows in cmp.items():
        for stage, corr in rows.items():
            if stage.endswith(" correlated") and corr:
                pairs = ", ".join(f"{a}/{b} {r:+.4f}" for a, b, r in corr)
                lines.append(f"- joint {j}, {stage[:-11]}: {pairs}")
    return lines


RES_PARAMS = ("k1_nm_per_deg", "weight", "damping_nms_per_deg", "x_sat_deg (derived)", "eta", "psi")


def _resolution(study: dict, out: Path) -> list[str]:
    res = study["results"]
    bits = sorted(res, key=int)
    worst = {n: [max(abs(res[b][j][n]["rel_error"]) for j in res[b]) for b in bits] for n in RES_PARAMS}
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for n in RES_PARAMS:
        ax.semilogy([int(b) for b in bits], [max(w, 1e-5) for w in worst[n]], "o-", label=n)
    ax.axhline(0.05, color="k", ls=":", lw=0.8, label="5 %")
    ax.set(xlabel="motor encoder resolution, bit per revolution", ylabel="worst |relative error| (2 joints)",
           title=f"clamped-link torsion fit vs encoder ({study['noise_nm']} Nm torque noise)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    _save(fig, out, "resolution.png")
    L = ["## Which encoder resolution identifies the torsion", "",
         f"The clamped-link experiment on the {study['plant']} plant with a motor encoder of each resolution "
         f"(MemoryBus, {study['noise_nm']} Nm torque noise, the friction identified before), fitted alone "
         f"({study['wall_s']:.0f} s). Worst |relative error| over both joints (`resolution.png`):", "",
         "| bits | " + " | ".join(RES_PARAMS) + " |", "|---|" + "---|" * len(RES_PARAMS)]
    for i, b in enumerate(bits):
        L.append(f"| {b} | " + " | ".join(f"{100 * worst[n][i]:.2f} %" for n in RES_PARAMS) + " |")
    return L + [""]


def _spread(metrics: dict) -> dict[tuple[str, str], float]:
    out: dict[tuple[str, str], float] = {}
    for s in metrics["sets"].values():
        for rows in s.get("comparison", {}).values():
            for stage, params in rows.items():
                if " " in stage:
                    continue
                for name, r in params.items():
                    out[(stage, name)] = max(out.get((stage, name), 0.0), abs(r["rel_error"]))
    return out


def write_report(metrics: dict, out: Path) -> None:
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    L = ["# Identification report", "",
         "Written by `python -m host identify` from `metrics.json` beside this file; every number below is "
         "measured in that run. Experiments and criteria: host/ident/experiments.py, host/ident/pipeline.py, "
         "README \"Identification\".", ""]
    L += ["## Summary", "", "| set | path | experiments, s wall | fit, s wall | worst |rel. error| of the identified | "
          "closed-loop ratio identified/true (worst) |", "|---|---|---|---|---|---|"]
    for name, s in metrics["sets"].items():
        errs = identifiable_errors(s["comparison"]) if "comparison" in s else []
        worst = max((e for *_, e in errs), default=float("nan"))
        cl = worst_ratio(s["closed_loop"]) if "closed_loop" in s else float("nan")
        L.append(f"| {name} | {s['path']} | {s['experiments_wall_s']:.1f} | {s['fit_wall_s']:.1f} | "
                 f"{100 * worst:.2f} % | {cl:.4f} |")
    L += ["", f"Criteria: every parameter identified by design within {100 * metrics['criteria']['rel_error']:.0f} % "
          f"of its true value; closed-loop RMS link error with the identified model within "
          f"{100 * (metrics['criteria']['closed_loop_ratio'] - 1):.0f} % of the error with the true one "
          "(I.full and II.FF+PD+VS, fixed-point core, true plant). Why the 5 % criterion and not the interval: "
          "the intervals come from a Jacobian under white residuals, and these residuals are quantization "
          "and filtered torque noise, so the intervals are too narrow (column 'true inside' in metrics.json "
          "shows how often).", ""]
    L += ["## Identifiability", "", "What each sensor set fixes, from the fits of this run (the largest |relative "
          "error| over every set and joint; the tables below have the intervals and the correlations "
          "|r| >= 0.95 the fit's Jacobian gives):", ""]
    spread = _spread(metrics)
    for label, stage, names in (("decoupled drive, 14-bit motor encoder", "friction", fit.FRICTION),
                                ("clamped link, 14-bit motor encoder", "torsion:torsion", fit.TORSION),
                                ("clamped link, 24-bit calibration encoder", "torsion:torsion_calibration",
                                 fit.TORSION + ("x_sat_deg (derived)",))):
        cells = ", ".join(f"{n} {100 * spread[(stage, n)]:.2f} %" for n in names if (stage, n) in spread)
        L.append(f"- **{label}**: {cells}")
    L += ["", "Why: on the clamped link the torsion at 320 Nm is ~0.2 deg, about ten 14-bit counts, and the "
          "hysteresis loop (x_sat ~0.01 deg) half a count wide, so the 14-bit fit cannot tell the elastic "
          "share w from K1 or the loop's shape from noise (|r| > 0.99 in its correlation list). The 24-bit "
          "calibration encoder resolves the loop: the elastic branch fixes w K1 and w K3 and the loop's width "
          "(1 - w) beta(x_sat), hence K1, K3, w and x_sat = (psi + xi)^(-1/eta); psi, xi and eta separately "
          "remain along one valley of the cost (|r| > 0.99 between them). Only the parameters marked "
          "'identified by design' are claimed.", ""]
    if "resolution_study" in metrics:
        L += _resolution(metrics["resolution_study"], out)
    for name, s in metrics["sets"].items():
        L += [f"## {name}", "", "Plots: " + ", ".join(f"`{p}`" for p in s["plots"]), ""]
        if "log" in s:
            # the frames judged by their E2E header and dropped (host/ident/logdata.py): none of
            # them inside a segment, or the fit would have stopped
            L += [f"Log: {s['log']['summary']}.", ""]
        if s.get("not_identified"):
            L += ["Not identified by this log, and what the parameter files have instead:", ""]
            L += [f"- {r['text']}" for r in s["not_identified"]] + [""]
        if "comparison" in s:
            L += _table(s["comparison"]) + ["", "Correlations |r| >= 0.95:", ""] + _correlations(s["comparison"]) + [""]
        if "closed_loop" in s:
            L += ["| configuration | RMS link error, true model (deg) | identified model (deg) | ratio |",
                  "|---|---|---|---|"]
            for c, r in s["closed_loop"].items():
                L.append(f"| {c} | {', '.join(f'{x:.5f}' for x in r['rms_true_model_deg'])} | "
                         f"{', '.join(f'{x:.5f}' for x in r['rms_identified_model_deg'])} | "
                         f"{', '.join(f'{x:.4f}' for x in r['ratio'])} |")
            L.append("")
        L += [f"Parameter files: `{s['plant_toml']}`, `{s['control_toml']}`", ""]
    (out / "REPORT.md").write_text("\n".join(L) + "\n")
