"""A commissioning's record as out/commission/NAME/REPORT.md, metrics.json and its plots."""
from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from host.commission import design as D  # noqa: E402
from host.commission import verify as V  # noqa: E402
from host.commission.run import Options, Record  # noqa: E402


def metrics(rec: Record) -> dict:
    """The record without its time series (JSON)."""
    val = {k: v for k, v in rec.validation.items() if not isinstance(v, np.ndarray)}
    return {"options": rec.options, "steps_s": rec.steps_s, "total_s": sum(rec.steps_s.values()),
            "drives_before": rec.drives_before, "identification": rec.identification,
            "design": [dataclasses.asdict(d) for d in rec.design], "design_notes": rec.design_notes, "gains": rec.gains,
            "payload": rec.payload,
            "verification": None if rec.verdict is None else rec.verdict.as_dict() | {"rows": list(rec.verdict.rows)},
            "stored": rec.stored, "validation": val, "refused": rec.refused, "files": rec.files}


def _plot_verification(v: V.Verdict, out: Path) -> str:
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    for kind, marker in (("interval", "o"), ("corner", "s"), ("payload", "^"), ("stress", "v"), ("nominal", "*")):
        rows = [r for r in v.rows if r["kind"] == kind and math.isfinite(r["rms_deg"])]
        ok = [r for r in rows if r["status"] == "ok"]
        bad = [r for r in rows if r["status"] != "ok"]
        ax.scatter([r["payload_kg"] for r in ok], [r["rms_deg"] for r in ok], marker=marker, s=60 if kind == "nominal" else 22,
                   label=f"{kind} ({len(rows)})", alpha=0.8)
        if bad:
            ax.scatter([r["payload_kg"] for r in bad], [r["rms_deg"] for r in bad], marker="x", color="red", s=30)
    ax.axhline(V.RATIO_MAX * v.nominal_rms_deg, color="k", ls="--", lw=0.8, label=f"{V.RATIO_MAX:g}x nominal")
    ax.set_xlabel("payload (kg)")
    ax.set_ylabel("link RMS error, worst joint (deg)")
    ax.set_yscale("log")
    ax.set_title(f"robustness verification: {'passed' if v.passed else 'FAILED'} ({v.ratio:.2f}x)", fontsize=10)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "verification.png", dpi=110)
    plt.close(fig)
    return "verification.png"


def _plot_validation(val: dict, out: Path) -> str:
    e, p, t = val["link_error_deg"], val["predicted_link_error_deg"], val["t_s"]
    nj = e.shape[1]
    fig, axes = plt.subplots(1, nj, figsize=(5.5 * nj, 3.4), squeeze=False)
    for j in range(nj):
        ax = axes[0, j]
        ax.plot(t[:p.shape[0]], p[:, j], lw=2.2, alpha=0.5, label="predicted (identified model)")
        ax.plot(t, e[:, j], lw=0.9, label="measured over the bus")
        ax.set_title(f"joint {j + 1}", fontsize=9)
        ax.set_xlabel("t (s)")
        ax.set_ylabel("q_r - q (deg)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "validation.png", dpi=110)
    plt.close(fig)
    return "validation.png"


def write(rec: Record, opts: Options, ident_plots: list[str]) -> Path:
    out = opts.folder
    m = metrics(rec)
    plots = list(ident_plots)
    if rec.verdict is not None:
        plots.append(_plot_verification(rec.verdict, out))
    if "link_error_deg" in rec.validation:
        plots.append(_plot_validation(rec.validation, out))
    m["plots"] = plots
    (out / "metrics.json").write_text(json.dumps(m, indent=1, default=float))
    L = [f"# Commissioning of {opts.robot} for {opts.approach}", "",
         f"`flexjoint commission --robot {opts.robot} --approach {opts.approach}` "
         f"(seed {opts.seed}, {opts.draws} verification draws, rated payload {opts.rated_payload_kg:g} kg).", ""]
    if rec.refused and rec.failed_after_store:
        L += [f"**Failed after storing: node(s) {', '.join(rec.stored) or 'none'} hold the new block.**", ""]
        L += [f"- {r}" for r in rec.refused] + [""]
    elif rec.refused:
        L += ["**Refused: nothing was stored.**", ""] + [f"- {r}" for r in rec.refused] + [""]
    L += ["## Steps", "", "| step | s |", "|---|---|"] + [f"| {k} | {v:.1f} |" for k, v in rec.steps_s.items()]
    L += [f"| total | {sum(rec.steps_s.values()):.1f} |", "", "## Drives before", ""]
    L += [f"- node {d['node']}: {d['state']}, CRC {d['param_crc32']}" for d in rec.drives_before]
    ident = rec.identification
    if ident:
        L += ["", "## Identified parameters (95 % intervals from the fit's Jacobian: a lower bound)", "",
              "| parameter | joint | value | 95 % interval | +- % |", "|---|---|---|---|---|"]
        for name, per in ident["values"].items():
            for j, r in per.items():
                lo, hi = r["ci95"]
                L.append(f"| {name} | {int(j) + 1} | {r['value']:.6g} | [{lo:.6g}, {hi:.6g}] | "
                         f"{100 * r['ci95_rel_halfwidth']:.3g} |")
        if ident["not_identified"]:
            L += ["", "Not identified by this data, and what the files have instead:", ""]
            L += [f"- {t}" for t in ident["not_identified"]]
    if rec.design:
        L += ["", "## Gains and how they were derived (host/commission/design.py)", "", "```"]
        for d in rec.design:
            L += d.derivation()
        L += ["```"]
        if rec.design_notes:
            L += ["", "Checked on the identified model as the plant (host/commission/verify.py settle_on_model):", ""]
            L += [f"- {n}" for n in rec.design_notes]
        L += ["", "| joint | Kp Nm/rad | Kd Nm s/rad | L 1/s | bw_v rad/s | w_c rad/s | L_d 1/s |", "|---|---|---|---|---|---|---|"]
        for i, g in enumerate(rec.gains):
            L.append(f"| {i + 1} | {g['kp_nm_per_rad']:.6g} | {g['kd_nms_per_rad']:.6g} | {g['l_per_s']:g} | "
                     f"{g['vel_bw_rad_s']:g} | {g['dob_bw_rad_s']:.6g} | {g['dob_l_per_s']:g} |")
        if opts.approach == "III.DOB":
            L += ["", f"III.DOB: the step's own gains are Kp + J w_c^2 and Kd + 2 J w_c (w_c = w_n / {D.DOB_WN_DIVISOR:g})."]
    v = rec.verdict
    if v is not None:
        n = {k: sum(r["kind"] == k for r in v.rows) for k in ("interval", "corner", "payload", "stress")}
        L += ["", "## Robustness verification (before anything was written)", "",
              f"- {len(v.rows)} plants around the identified model, {v.wall_s:.1f} s on {v.workers} dask workers "
              "(host/commission/verify.py says what each kind is):",
              f"  - {n['interval']} within the intervals +-{100 * V.MARGIN_REL:.0f} %, every group at once, a payload "
              f"in [0, {opts.rated_payload_kg:g}] kg: predicted worst case **{v.worst_interval_rms_deg:.4f} deg**",
              f"  - {n['corner']} corners at +-{100 * V.CORNER_REL:.0f} % in every group at once, no payload: worst "
              f"**{v.worst_corner_rms_deg:.4f} deg**",
              f"  - {n['payload']} payloads up to {opts.rated_payload_kg:g} kg on the identified model: worst "
              f"**{v.worst_payload_rms_deg:.4f} deg**",
              f"  - reported, not judged: {n['stress']} corners with the rated payload on top: worst "
              f"{v.worst_stress_rms_deg:.4f} deg",
              f"- nominal link RMS (the identified model as the plant): **{v.nominal_rms_deg:.4f} deg**",
              f"- worst judged plant over nominal **{v.ratio:.2f}x** (criterion: at most {V.RATIO_MAX:g}x, no breakdown "
              f"beyond {V.BREAKDOWN_DEG:g} deg, no fault, saturated at most {100 * V.SATURATED_MAX:g} % of the periods): "
              f"**{'passed' if v.passed else 'FAILED'}**"]
        L += [f"  - {r}" for r in v.reasons]
    if rec.stored:
        L += ["", "## Stored", ""] + [f"- node {n}: CRC {s['crc32']}: STORE's answer {s['store_answer']}, HEARTBEAT "
                                      f"{s['heartbeat_after_store']}, after RESET_NODE {s['heartbeat_after_reset']}; "
                                      f"`{rec.files.get('node' + n, '')}`" for n, s in rec.stored.items()]
    val = rec.validation
    if val:
        lo, hi = val["predicted_band_deg"]
        L += ["", "## Validation over the bus", "",
              f"- measured link RMS (worst joint): **{val['measured_rms_deg']:.4f} deg** "
              f"(per joint {', '.join(f'{x:.4f}' for x in val['measured_rms_deg_per_joint'])}), max "
              f"{val['measured_max_deg']:.4f} deg",
              f"- predicted: {val['predicted_nominal_rms_deg']:.4f} deg on the identified model, "
              f"band {lo:.4f}-{hi:.4f} deg: **{'within' if val['within_prediction'] else 'OUTSIDE'}**",
              f"- {val['cycles_per_s']:.0f} cycles/s over the bus (lockstep)"]
    L += ["", "## Plots", ""] + [f"![{p}]({p})" for p in plots]
    L += ["", "## Files", ""] + [f"- {k}: `{v}`" for k, v in rec.files.items()]
    path = out / "REPORT.md"
    path.write_text("\n".join(L) + "\n")
    return path
