"""out/sweep/REPORT.md and its plots, from the results on disk alone (no number typed by hand).

What a user reads: the nominal accuracy of the configurations (the six of Sec. V and the third,
III.DOB, with its goal checked per group: third_goal); the RMS and final link error
against the model error of each parameter group (one group at a time); where each configuration
breaks down (beyond the spec's RMS threshold, saturated, a driver fault, unstable); the breakdown
rate with every parameter off at once; a ranking of the parameters by how much their error hurts
(standardized regression coefficients of log RMS on |e| over the Monte-Carlo draws, with R^2);
the operating conditions; and the free fall of Fig. 5 over mass convention and initial pose.
"""
from __future__ import annotations

import json
import math
from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from host.loop.closed_loop import CONFIGS, MAIN_CONFIGS, PAPER_CONFIGS, THIRD_CONFIG  # noqa: E402
from host.sweep.design import PARAMETERS  # noqa: E402
from host.sweep.freefall import PAPER_CREEP_DEG, PAPER_SETTLE_S  # noqa: E402
from host.sweep.spec import GROUPS, SweepSpec  # noqa: E402

OPERATING = {"payload": "payload_kg", "encoder": "encoder_bits", "delay": "actuation_delay_periods",
             "observer": "observer_l_per_s", "sample_rate": "sample_period_s"}
BAD = ("breakdown", "saturated", "fault", "unstable", "rejected")
# issue 11 item 5: the third configuration's goal, checked on the results
GOAL_LEVEL = 0.2              # model error in every group up to +-20 %
GOAL_GROWTH = 2.0             # worst-joint RMS within 2x of its own nominal
GOAL_NOMINAL = 1.1            # nominal RMS within 10 % of the best of the paper's six


def _fmt(x: float, digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return f"{x:.{digits}g}"


def _group_of_block(rows: list[dict]) -> dict[str, str]:
    """Grid blocks that vary exactly one error group: block -> group."""
    out = {}
    for block in {r["block"] for r in rows}:
        rs = [r for r in rows if r["block"] == block]
        if rs[0]["block"].startswith("mc"):
            continue
        varied = [g for g, ps in GROUPS.items() if any(r[f"err_{ps[0]}"] != 0.0 for r in rs)]
        if len(varied) == 1 and all(r["level"] > 0 for r in rs):
            out[block] = varied[0]
    return out


def _by(rows, *keys):
    d = defaultdict(list)
    for r in rows:
        d[tuple(r[k] for k in keys)].append(r)
    return d


def _nominal(rows: list[dict]) -> dict[tuple[str, str], dict]:
    """(gain unit, config) -> the run without any error at nominal conditions."""
    out = {}
    for r in rows:
        if r["block"] == "nominal":
            out[(r["gain_unit"], r["config"])] = r
    return out


def _signed_level(r: dict, group: str) -> float:
    return r[f"err_{GROUPS[group][0]}"]


def _value(r: dict, metric: str) -> float:
    """A metric of a run, inf when the run did not complete (fault, unstable, rejected): plotted
    at the top and never counted as good."""
    v = r[metric]
    return v if r["status"] in ("ok", "breakdown", "saturated") and v is not None and math.isfinite(v) else math.inf


def plot_group_curves(rows: list[dict], units: list[str], metric: str, threshold: float | None, path: Path) -> Path:
    g_of = _group_of_block(rows)
    groups = [g for g in GROUPS if g in g_of.values()]
    nominal = _nominal(rows)
    fig, axes = plt.subplots(len(units), max(1, len(groups)), figsize=(4.2 * max(1, len(groups)), 3.4 * len(units)),
                             squeeze=False)
    for i, unit in enumerate(units):
        for j, g in enumerate(groups):
            ax = axes[i][j]
            rs = [r for r in rows if g_of.get(r["block"]) == g and r["gain_unit"] == unit]
            for c in CONFIGS:
                pts = [(100 * _signed_level(r, g), _value(r, metric)) for r in rs if r["config"] == c]
                if (unit, c) in nominal:
                    pts.append((0.0, _value(nominal[(unit, c)], metric)))
                pts.sort(key=lambda t: t[0])
                if not pts:
                    continue
                x = [p[0] for p in pts]
                y = [min(p[1], 1e3) for p in pts]
                bold = c in MAIN_CONFIGS or c == THIRD_CONFIG
                ax.semilogy(x, y, marker="o", ms=3, lw=2.2 if bold else 1.0, label=c, ls="-" if bold else "--",
                            **({"color": "k"} if c == THIRD_CONFIG else {}))
            if threshold is not None:
                ax.axhline(threshold, color="k", lw=0.8, ls=":")
            ax.set_title(f"{g}, gains per {unit}", fontsize=9)
            ax.set_xlabel("model error of the group, %")
            ax.set_ylabel(f"{metric.replace('_deg', '')} link error, deg (worst joint)")
            ax.grid(True, which="both", alpha=0.3)
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def sensitivity(rows: list[dict], unit: str, config: str) -> tuple[list[tuple[str, float]], float, int]:
    """Standardized regression coefficients of log10(RMS) on |e| of each parameter over the
    Monte-Carlo runs that completed (a fault or instability gets the largest RMS seen, so it
    weighs as the worst); ([(parameter, SRC)] largest first, R^2, n)."""
    rs = [r for r in rows if r["block"].startswith("mc") and r["gain_unit"] == unit and r["config"] == config
          and r["status"] != "rejected"]
    params = [p for p in PARAMETERS if any(r[f"err_{p}"] != 0.0 for r in rs)]
    if len(rs) < len(params) + 3:
        return [], math.nan, len(rs)
    finite = [r["rms_deg"] for r in rs if _value(r, "rms_deg") < math.inf]
    worst = max(finite) if finite else 1.0
    y = np.log10([max(r["rms_deg"], 1e-9) if _value(r, "rms_deg") < math.inf else worst for r in rs])
    X = np.array([[abs(r[f"err_{p}"]) for p in params] for r in rs])
    Xs = (X - X.mean(axis=0)) / np.where(X.std(axis=0) > 0, X.std(axis=0), 1.0)
    ys = (y - y.mean()) / (y.std() if y.std() > 0 else 1.0)
    A = np.column_stack([Xs, np.ones(len(rs))])
    coef, *_ = np.linalg.lstsq(A, ys, rcond=None)
    pred = A @ coef
    r2 = 1.0 - float(np.sum((ys - pred) ** 2) / max(np.sum((ys - ys.mean()) ** 2), 1e-300))
    ranked = sorted(zip(params, coef[:-1].tolist()), key=lambda t: -abs(t[1]))
    return ranked, r2, len(rs)


def plot_sensitivity(rows: list[dict], units: list[str], path: Path) -> Path:
    fig, axes = plt.subplots(1, len(units), figsize=(6.5 * len(units), 4.2), squeeze=False)
    for i, unit in enumerate(units):
        ax = axes[0][i]
        ranked = {c: dict(sensitivity(rows, unit, c)[0]) for c in MAIN_CONFIGS}
        params = [p for p in PARAMETERS if any(p in ranked[c] for c in MAIN_CONFIGS)]
        x = np.arange(len(params))
        for k, c in enumerate(MAIN_CONFIGS):
            ax.bar(x + (k - 0.5) * 0.4, [ranked[c].get(p, 0.0) for p in params], width=0.4, label=c)
        ax.set_xticks(x, params, rotation=60, ha="right", fontsize=7)
        ax.set_ylabel("SRC of log RMS on |model error|")
        ax.set_title(f"which parameter's error hurts, gains per {unit}", fontsize=9)
        ax.axhline(0, color="k", lw=0.6)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _breakdown_level(rows: list[dict], unit: str, config: str, group_blocks: list[str], group: str) -> str:
    """The smallest |e| of the group at which the configuration is not 'ok', with the status."""
    rs = sorted(((abs(_signed_level(r, group)), r) for r in rows if r["block"] in group_blocks
                 and r["gain_unit"] == unit and r["config"] == config), key=lambda t: t[0])
    for lvl, r in rs:
        if r["status"] != "ok":
            sign = "+" if _signed_level(r, group) > 0 else "-"
            return f"{sign}{100 * lvl:.0f} % ({r['status']})"
    return "holds to " + (f"+-{100 * rs[-1][0]:.0f} %" if rs else "-")


def _mc_table(rows: list[dict], unit: str, nominal: dict) -> list[str]:
    mcs = sorted({r["block"] for r in rows if r["block"].startswith("mc")}, key=lambda b: min(
        r["level"] for r in rows if r["block"] == b))
    if not mcs:
        return []
    lines = ["| configuration | " + " | ".join(f"+-{100 * _level(rows, b):.0f} %: broken / median RMS x nominal"
                                                 for b in mcs) + " |",
             "|---|" + "---|" * len(mcs)]
    for c in CONFIGS:
        cells = []
        for b in mcs:
            rs = [r for r in rows if r["block"] == b and r["gain_unit"] == unit and r["config"] == c]
            if not rs:
                cells.append("-")
                continue
            bad = sum(r["status"] in BAD for r in rs)
            nom = nominal.get((unit, c), {}).get("rms_deg", math.nan)
            med = float(np.median([_value(r, "rms_deg") for r in rs]))
            cells.append(f"{bad}/{len(rs)} / {_fmt(med / nom if nom else math.nan, 2)}")
        lines.append(f"| {c} | " + " | ".join(cells) + " |")
    return lines


def _level(rows, block) -> float:
    return max(r["level"] for r in rows if r["block"] == block)


def _degradation(rows: list[dict], unit: str, nominal: dict) -> dict[str, tuple[int, int, float, float, float]]:
    """Per configuration over every model-error run (one group at a time and all at once):
    (broken, runs, median worst-joint RMS deg, median RMS / nominal RMS, nominal RMS deg)."""
    g_of = _group_of_block(rows)
    err_rows = [r for r in rows if (r["block"] in g_of or r["block"].startswith("mc")) and r["gain_unit"] == unit]
    out = {}
    for c in CONFIGS:
        rs = [r for r in err_rows if r["config"] == c]
        if not rs or (unit, c) not in nominal:
            continue
        nom = nominal[(unit, c)]["rms_deg"]
        vals = [_value(r, "rms_deg") for r in rs]
        out[c] = (sum(r["status"] in BAD for r in rs), len(rs), float(np.median(vals)),
                  float(np.median(vals)) / nom, nom)
    return out


def _verdict(rows: list[dict], unit: str, nominal: dict) -> list[str]:
    """The answer for one reading of the gains: a table of the six, and a sentence on the two
    main approaches (fewer breakdowns first, then the smaller median RMS under error)."""
    d = _degradation(rows, unit, nominal)
    a, b = MAIN_CONFIGS
    if a not in d or b not in d:
        return []
    L = [f"Gains per {unit}: every model-error run (one group at a time and all at once):", "",
         "| configuration | broken down | median RMS under error, deg | x its nominal | nominal RMS, deg |",
         "|---|---|---|---|---|"]
    for c, (bad, n, med, growth, nom) in d.items():
        L.append(f"| {c} | {bad}/{n} ({100 * bad / n:.0f} %) | {_fmt(med)} | {_fmt(growth)} | {_fmt(nom)} |")
    (ba, na, ma, ga, _), (bb, _, mb, gb, _) = d[a], d[b]
    if abs(ba - bb) <= max(1, round(0.02 * na)):      # a run or two of a hundred and more: no difference
        first = (f"{a} and {b} break down about equally often ({ba} and {bb} of {na} runs)" if ba != bb
                 else f"{a} and {b} break down equally often ({ba} of {na} runs)")
    else:
        more, less = (a, b) if ba < bb else (b, a)
        first = (f"{more} breaks down less often ({min(ba, bb)} of {na} runs against {max(ba, bb)} for {less})")
    acc = a if ma < mb else b
    grow = a if ga < gb else b
    L += ["", f"**Gains per {unit}**: {first}; under error {acc} stays the more accurate (median RMS "
          f"{_fmt(min(ma, mb))} against {_fmt(max(ma, mb))} deg), and {grow} loses less of its nominal accuracy "
          f"(x {_fmt(min(ga, gb))} against x {_fmt(max(ga, gb))}).", ""]
    return L


def third_goal(rows: list[dict], unit: str, nominal: dict) -> dict | None:
    """The goal of the third configuration for one reading of the gains, from the rows: per group
    (one at a time, |e| <= GOAL_LEVEL) and for the Monte-Carlo block at GOAL_LEVEL, the worst RMS
    over its nominal RMS (inf for a run that did not end 'ok' or 'breakdown'); and its nominal RMS
    over the best nominal of the paper's six. None when the study did not run it."""
    if (unit, THIRD_CONFIG) not in nominal:
        return None
    nom = nominal[(unit, THIRD_CONFIG)]["rms_deg"]
    paper = {c: nominal[(unit, c)]["rms_deg"] for c in PAPER_CONFIGS if (unit, c) in nominal}
    g_of = _group_of_block(rows)
    sets = {g: [r for r in rows if g_of.get(r["block"]) == g and abs(_signed_level(r, g)) <= GOAL_LEVEL + 1e-9]
            for g in GROUPS if g in g_of.values()}
    mc = [b for b in {r["block"] for r in rows if r["block"].startswith("mc")} if abs(_level(rows, b) - GOAL_LEVEL) < 1e-9]
    if mc:
        sets[f"all at once (Monte Carlo +-{100 * GOAL_LEVEL:.0f} %)"] = [r for r in rows if r["block"] in mc]
    groups = {}
    for g, rs in sets.items():
        rs = [r for r in rs if r["gain_unit"] == unit and r["config"] == THIRD_CONFIG]
        if rs:
            worst = max(_value(r, "rms_deg") for r in rs)
            groups[g] = {"runs": len(rs), "worst_rms_deg": worst, "ratio": worst / nom,
                         "holds": worst / nom <= GOAL_GROWTH}
    best = min(paper, key=paper.get) if paper else None
    nom_ratio = nom / paper[best] if best else math.nan
    return {"nominal_rms_deg": nom, "best_of_six": best, "best_of_six_rms_deg": paper.get(best, math.nan),
            "nominal_ratio": nom_ratio, "nominal_holds": nom_ratio <= GOAL_NOMINAL, "groups": groups,
            "holds": nom_ratio <= GOAL_NOMINAL and bool(groups) and all(v["holds"] for v in groups.values())}


def _third_section(goals: dict[str, dict]) -> list[str]:
    if not goals:
        return []
    L = [f"## The third configuration ({THIRD_CONFIG})", "",
         f"Issue 11's goal: link RMS within {GOAL_GROWTH:g}x of its own nominal under +-{100 * GOAL_LEVEL:.0f} % "
         f"error in every parameter group, nominal RMS within {100 * (GOAL_NOMINAL - 1):.0f} % of the best of the "
         "paper's six. Control II with a motor-side disturbance observer on the tracking error and the stiffness "
         "w_c it needs (ARCHITECTURE.md, firmware/FIXED_POINT.md).", ""]
    for u, g in goals.items():
        cells = [f"{name}: {'holds' if v['holds'] else 'does not hold'} (x{_fmt(v['ratio'])}, worst "
                 f"{_fmt(v['worst_rms_deg'])} deg of {v['runs']} runs)" for name, v in g["groups"].items()]
        L += [f"- **Gains per {u}: the goal {'holds' if g['holds'] else 'does not hold'}.** Nominal "
              f"{_fmt(g['nominal_rms_deg'])} deg, x{_fmt(g['nominal_ratio'])} of the best of the six "
              f"({g['best_of_six']}, {_fmt(g['best_of_six_rms_deg'])} deg): "
              f"{'holds' if g['nominal_holds'] else 'does not hold'}. " + "; ".join(cells) + "."]
    return L + [""]


def write_report(spec: SweepSpec, rows: list[dict], falls: list[dict], out: Path, timing: dict | None = None) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    units = [u for u in spec.gain_units if any(r["gain_unit"] == u for r in rows)]
    nominal = _nominal(rows)
    g_of = _group_of_block(rows)
    th = spec.thresholds
    plot_group_curves(rows, units, "rms_deg", th.rms_deg, out / "rms_vs_model_error.png")
    plot_group_curves(rows, units, "final_deg", None, out / "final_vs_model_error.png")
    plot_sensitivity(rows, units, out / "sensitivity.png")
    L = [f"# Robustness sweep `{spec.name}`: which approach tolerates a wrong model", "",
         "Generated by `python -m host sweep` from the results in `results/` (one Parquet row per run); "
         "no number here is typed by hand.", ""]
    status_count = defaultdict(int)
    for r in rows:
        status_count[r["status"]] += 1
    L += [f"{len(rows)} closed-loop runs of the 5 s trajectory (Fig. 6) on the fixed-point C core in the "
          f"compiled loop, {len(CONFIGS) if len(spec.configs) == len(CONFIGS) else len(spec.configs)} "
          f"configurations, gains read per {' and per '.join(units)}; seed {spec.seed}. Status of the runs: "
          + ", ".join(f"{k} {v}" for k, v in sorted(status_count.items())) + "."]
    if timing:
        L += ["", f"Wall time {timing['wall_s']:.1f} s on {timing['workers']} dask workers "
              f"({timing['runs_per_s']:.1f} runs/s); this call ran {timing['runs_now']} of them"
              + (f"; 1-minute load average {timing['load_avg_1min_before_after'][0]:g} before, "
                 f"{timing['load_avg_1min_before_after'][1]:g} after, on {timing['cpus']} CPUs"
                 if "load_avg_1min_before_after" in timing else "") + "."]
    L += ["", "Model = Table II x (1 + e): friction (Fc, Fs, B, V, mu, gamma), hysteresis (K1, K3, w, psi, xi, "
          "eta), inertia (motor J, link I), in the drivers and the feed-forward; damping: the plant's D off "
          "Table II (no controller models it). A run is *broken down* when its worst joint's link RMS "
          f"exceeds {th.rms_deg:g} deg, *saturated* when more than {100 * th.saturated_fraction:g} % of the "
          "periods have a torque at tau_max, *fault* when a driver latched a fault (e.g. 331, velocity "
          "beyond the limit), *unstable* when the plant state became non-finite.", ""]
    L += ["## The answer", ""] + sum((_verdict(rows, u, nominal) for u in units), [])
    goals = {u: g for u in units if (g := third_goal(rows, u, nominal)) is not None}
    L += _third_section(goals)
    tops = []
    for u in units:
        for c in MAIN_CONFIGS:
            ranked, r2, _ = sensitivity(rows, u, c)
            if ranked:
                tops.append(f"{c} per {u}: {ranked[0][0]} (SRC {ranked[0][1]:+.2f}), then {ranked[1][0]}")
    if tops:
        L += ["The parameter whose error hurts most (Monte Carlo, below): " + "; ".join(tops) + ".", ""]
    for u in units:
        joints = sorted({int(k.rsplit("_j", 1)[1]) for r in nominal.values() for k in r
                         if k.startswith("rms_deg_j")})
        head = [f"RMS j{j}" for j in joints] + [f"final j{j}" for j in joints]
        L += [f"## Nominal model, gains per {u}", "",
              "| configuration | " + " | ".join(head) + " | status |", "|---|" + "---|" * (len(head) + 1)]
        for c in CONFIGS:
            r = nominal.get((u, c))
            if r:
                cells = [_fmt(r[f"rms_deg_j{j}"]) for j in joints] + [_fmt(r[f"final_deg_j{j}"]) for j in joints]
                L.append(f"| {c} | " + " | ".join(cells) + f" | {r['status']} |")
        L.append("")
    L += ["## How the runs ended", "", "Runs per status over the whole study (fault codes: jointfw.h's jfw_err_t):", ""]
    for u in units:
        L += [f"Gains per {u}:", "", "| configuration | " + " | ".join(("ok",) + BAD) + " | faults seen |",
              "|---|" + "---|" * (len(BAD) + 2)]
        for c in CONFIGS:
            rs = [r for r in rows if r["gain_unit"] == u and r["config"] == c]
            if not rs:
                continue
            codes = defaultdict(int)
            for r in rs:
                if r["status"] == "fault":
                    codes[r["message"].split(":")[0] or str(r["stop"])] += 1
            L.append(f"| {c} | " + " | ".join(str(sum(r["status"] == st for r in rs)) for st in ("ok",) + BAD)
                     + " | " + (", ".join(f"{k} x{v}" for k, v in sorted(codes.items())) or "-") + " |")
        L.append("")
    L += ["## One group at a time", "",
          "![RMS link error against the model error](rms_vs_model_error.png)", "",
          "![final link error (mean |e| after the return, t > 3.2 s)](final_vs_model_error.png)", "",
          "Where each configuration first leaves 'ok' (the smallest |e| of the group, its sign and the status):", ""]
    groups = [g for g in GROUPS if g in g_of.values()]
    for u in units:
        L += [f"Gains per {u}:", "", "| configuration | " + " | ".join(groups) + " |", "|---|" + "---|" * len(groups)]
        for c in CONFIGS:
            cells = [_breakdown_level(rows, u, c, [b for b, g in g_of.items() if g == grp], grp) for grp in groups]
            L.append(f"| {c} | " + " | ".join(cells) + " |")
        L.append("")
    if any(r["block"].startswith("mc") for r in rows):
        L += ["## Every parameter off at once (Monte Carlo)", "",
              "Each parameter of each group drawn uniformly within +-level, independently; broken = any status "
              "but ok.", ""]
        for u in units:
            L += [f"Gains per {u}:", ""] + _mc_table(rows, u, nominal) + [""]
        L += ["### Which parameter's error hurts", "", "![sensitivity](sensitivity.png)", "",
              "Standardized regression coefficients of log10(worst-joint RMS) on |e| of each parameter over all "
              "Monte-Carlo draws (a positive SRC: the larger that parameter's error, the larger the RMS). "
              "Largest |SRC| first:", ""]
        for u in units:
            for c in (*MAIN_CONFIGS, THIRD_CONFIG):
                ranked, r2, n = sensitivity(rows, u, c)
                if ranked:
                    L.append(f"- gains per {u}, **{c}** (n = {n}, R^2 = {_fmt(r2, 2)}): "
                             + ", ".join(f"{p} {s:+.2f}" for p, s in ranked[:6]))
        L.append("")
    op_rows = [r for r in rows if r["block"] in OPERATING]
    if op_rows:
        L += ["## Operating conditions (nominal model)", "", "Worst-joint RMS link error, deg:", ""]
        for u in units:
            L += [f"Gains per {u}:", "", "| condition | " + " | ".join(CONFIGS) + " |", "|---|" + "---|" * len(CONFIGS)]
            for (block, key), rs in sorted(_by([r for r in op_rows if r["gain_unit"] == u], "block", "index").items()):
                r0 = rs[0]
                label = f"{OPERATING[block]} = {r0[OPERATING[block]]:g}"
                by_c = {r["config"]: r for r in rs}
                L.append(f"| {label} | " + " | ".join(
                    (_fmt(by_c[c]["rms_deg"]) + ("" if by_c[c]["status"] == "ok" else f" ({by_c[c]['status']})"))
                    if c in by_c else "-" for c in CONFIGS) + " |")
            L.append("")
    if falls:
        L += ["## The free fall of Fig. 5 (plant only)", "",
              f"The paper: final equilibrium after about {PAPER_SETTLE_S:.0f} s, creep about "
              f"{PAPER_CREEP_DEG[0]:g} deg (joint 1) and {PAPER_CREEP_DEG[1]:g} deg (joint 2) after t = 5 s, from "
              "theta(0) = [0, 0] deg. Settled: the motor positions stay within one encoder count of their final "
              "value; a factor 2 of the paper's figure counts as like the paper.", "",
              "| mass convention | initial pose, deg | settled after, s | creep j1, deg | creep j2, deg | like the paper |",
              "|---|---|---|---|---|---|"]
        for f in sorted(falls, key=lambda f: f["fall_id"]):
            like = ("settle and creep" if f["settle_like_paper"] and f["creep_like_paper"] else
                    "settle only" if f["settle_like_paper"] else "creep only" if f["creep_like_paper"] else "no")
            settle = _fmt(f["settle_time_s"], 4) + ("" if f["settled"] else f" (not by {f['t_end_s']:g} s)")
            L.append(f"| {f['mass_convention']} | [{f['q1_0_deg']:g}, {f['q2_0_deg']:g}] | {settle} | "
                     f"{_fmt(f['creep_deg_j1'])} | {_fmt(f['creep_deg_j2'])} | {like} |")
        both = [f for f in falls if f["settle_like_paper"] and f["creep_like_paper"]]
        L += ["", ("Settings that give the paper's figures: " + ", ".join(f["fall_id"] for f in both)) if both else
              "No setting of mass convention and initial pose gives both the paper's settling time and its creep."]
    path = out / "REPORT.md"
    path.write_text("\n".join(L) + "\n")
    (out / "summary.json").write_text(json.dumps({"runs": len(rows), "status": dict(status_count),
                                                  "third_configuration": goals, "timing": timing or {}}, indent=1))
    return path

