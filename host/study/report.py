"""out/paper/REPORT.md: each claim of Section V beside what this project measured.

A claim is evaluated from metrics.json only, so the same checks run for every reading of the
paper's ambiguous choices (the sensitivity table) and nothing is written by hand.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

Metrics = dict


@dataclass(frozen=True)
class Claim:
    section: str
    text: str                      # the paper's claim, paraphrased with its figure
    check: Callable[[Metrics], tuple[bool, str]]   # (holds, what was measured)


def _rms(m: Metrics, c: str, j: int) -> float:
    return m["runs"][c]["rms_deg"][j]


def _final(m: Metrics, c: str, j: int) -> float:
    return m["runs"][c]["final_deg"][j]


def _order(m: Metrics, better: str, worse: str, key: Callable[[Metrics, str, int], float]) -> tuple[bool, str]:
    vals = [(key(m, better, j), key(m, worse, j)) for j in range(2)]
    ok = all(b < w for b, w in vals)
    txt = "; ".join(f"joint {j + 1}: {better} {b:.4g} vs {worse} {w:.4g} deg" for j, (b, w) in enumerate(vals))
    return ok, txt


def _best(m: Metrics, winner: str, others: tuple[str, ...]) -> tuple[bool, str]:
    """winner has the smallest RMS error of the group, for both joints."""
    results = [_order(m, winner, o, _rms) for o in others]
    return all(ok for ok, _ in results), "; ".join(txt for _, txt in results)


def _ff(m: Metrics, key: str) -> list[float]:
    return m["free_fall"][key]


def _creep_check(m: Metrics) -> tuple[bool, str]:
    c = _ff(m, "creep_after_5s_deg")
    ok = 0.5 <= c[0] <= 2.0 and 4.5 <= c[1] <= 18.0
    return ok, f"creep after t = 5 s: {c[0]:.3g} deg (joint 1), {c[1]:.3g} deg (joint 2); within a factor 2 counts as reproduced"


def _settle_check(m: Metrics) -> tuple[bool, str]:
    t = m["free_fall"]["settle_time_s"]
    ok = 450.0 <= t <= 1800.0
    return ok, f"motor positions stay within one encoder count of their final value after t = {t:.1f} s (factor 2 of 900 s counts)"


def _lost_motion_check(m: Metrics) -> tuple[bool, str]:
    d = _ff(m, "final_torsion_deg")
    ok = all(abs(x) > 1e-4 for x in d)
    return ok, f"final torsion {d[0]:.4g} deg, {d[1]:.4g} deg"


def _second_stops_first(m: Metrics) -> tuple[bool, str]:
    t = m["free_fall"].get("large_motion_end_s")
    span = m["free_fall"].get("excursion_deg")
    if t is None or span is None:
        return False, "not measured"
    # "stops its large displacement" presumes one: both joints must have moved by degrees
    ok = t[1] < t[0] and min(span) >= 5.0
    return ok, (f"|dtheta| last above 0.1 rad/s at t = {t[0]:.3g} s (joint 1), {t[1]:.3g} s (joint 2); "
                f"motor excursion {span[0]:.3g} deg, {span[1]:.3g} deg (both >= 5 deg needed)")


def _vs_check(m: Metrics) -> tuple[bool, str]:
    e = m["vs_torsion_rms_err_deg"]
    amp = m.get("torsion_rms_deg_II.FF+PD+VS", [float("nan")] * 2)
    ok = all(ei < 0.2 * ai for ei, ai in zip(e, amp))
    return ok, (f"RMS(VS - plant torsion) = {e[0]:.3g}, {e[1]:.3g} deg against RMS torsion {amp[0]:.3g}, "
                f"{amp[1]:.3g} deg (under 20 % counts as 'coincide well')")


def _root_locus_check(m: Metrics) -> tuple[bool, str]:
    rl = m.get("root_locus")
    if rl is None:
        return False, "not measured"
    lim, used = rl["kp_stable_max_nm_per_rad"], rl["kp_used_nm_per_rad"]
    ok = lim >= 10.0 * used
    return ok, (f"all roots but the rigid-body one at s = 0 in the left half-plane up to Kp = {lim:.3g} Nm/rad "
                f"(swept to {rl['kp_swept_nm_per_rad'][1]:.3g}); Kp used {used:.3g} Nm/rad; 10x margin counts")


CLAIMS: list[Claim] = [
    Claim("IV (Fig. 2)", "The virtual-sensor feedback u = Kp Delta~ admits a relatively large Kp without instability.",
          _root_locus_check),
    Claim("V (Fig. 5)", "In the free fall the 2nd joint stops its large displacement earlier than the 1st.",
          _second_stops_first),
    Claim("V (Fig. 5)", "Hysteresis lost motion: non-zero torsion at steady state.", _lost_motion_check),
    Claim("V (Fig. 5)", "Final equilibrium after about t = 900 s.", _settle_check),
    Claim("V (Fig. 5)", "Creeping displacement about 1 deg (1st joint) and 9 deg (2nd joint).", _creep_check),
    Claim("V.A (Fig. 7)", "FF+PD (theta_r = q_r) improves on FF alone.",
          lambda m: _order(m, "I.FF+PD", "I.FF", _rms)),
    Claim("V.A (Fig. 7)", "The full Control I has the highest accuracy of the three.",
          lambda m: _best(m, "I.full", ("I.FF+PD", "I.FF"))),
    Claim("V.A (Fig. 7)", "At t > 3 s the full Control I is inferior to FF+PD with theta_r = q_r.",
          lambda m: _order(m, "I.FF+PD", "I.full", _final)),
    Claim("V.B (Fig. 9)", "The reduced FF of Control II alone is inferior to Control I's FF alone.",
          lambda m: _order(m, "I.FF", "II.FF", _rms)),
    Claim("V.B (Fig. 9)", "FF+PD+VS gives the best accuracy of Control II's configurations.",
          lambda m: _best(m, "II.FF+PD+VS", ("II.FF+PD", "II.FF"))),
    Claim("V.B (Fig. 9)", "FF+PD+VS is inferior to the full Control I.",
          lambda m: _order(m, "I.full", "II.FF+PD+VS", _rms)),
    Claim("V.B (Fig. 9)", "At t > 3 s Control II copes better with the lost motion than Control I.",
          lambda m: _order(m, "II.FF+PD+VS", "I.full", _final)),
    Claim("V.B (Fig. 8)", "The VS prediction coincides well with the plant torsion.", _vs_check),
]


def evaluate(m: Metrics) -> list[tuple[Claim, bool, str]]:
    return [(c, *c.check(m)) for c in CLAIMS]


def _runs_table(m: Metrics) -> list[str]:
    lines = ["| configuration | RMS j1 | RMS j2 | max j1 | max j2 | final j1 | final j2 |",
             "|---|---|---|---|---|---|---|"]
    for c, r in m["runs"].items():
        lines.append(f"| {c} | " + " | ".join(f"{v:.4g}" for v in (*r["rms_deg"], *r["max_deg"], *r["final_deg"])) + " |")
    return lines


def render(m: Metrics, variants: dict[str, Metrics], notes: list[str]) -> str:
    out = ["# The paper's Section V claims, against this project's measurements", "",
           "Generated by `make figures` (`python -m host figures`) from `out/paper/metrics.json`; "
           "nothing here is typed by hand. Link errors are q_r - q in deg; 'final' is the mean |error| "
           "over t > 3.2 s. Default reading: " + m.get("variant", "") + ".", "",
           "## Claims", "", "| section | the paper says | measured | reproduced |", "|---|---|---|---|"]
    for claim, ok, txt in evaluate(m):
        out.append(f"| {claim.section} | {claim.text} | {txt} | {'yes' if ok else '**no**'} |")
    out += ["", "## Link errors (deg), default reading", ""] + _runs_table(m)
    out += ["", "## Sensitivity to the paper's ambiguous choices", "",
            "Each claim evaluated under each reading of the mass convention (m1 = m2 = m, 'equal', or "
            "m1 = 2 m2 = m, 'half') and of the Table I gain units (Nm/rad as printed, or Nm/deg). "
            "The free-fall claims do not depend on the gains; they are re-run per mass convention.", "",
            "| claim | " + " | ".join(variants) + " |", "|---|" + "---|" * len(variants)]
    evaluated = {v: evaluate(vm) for v, vm in variants.items()}
    for i, claim in enumerate(CLAIMS):
        out.append(f"| {claim.text} | " + " | ".join("yes" if evaluated[v][i][1] else "no" for v in variants) + " |")
    out += ["", "RMS link error per configuration and reading (deg):", "",
            "| configuration | " + " | ".join(variants) + " |", "|---|" + "---|" * len(variants)]
    for c in m["runs"]:
        out.append(f"| {c} | " + " | ".join(
            f"{variants[v]['runs'][c]['rms_deg'][0]:.3g} / {variants[v]['runs'][c]['rms_deg'][1]:.3g}"
            for v in variants) + " |")
    out += ["", "![sensitivity](sensitivity.png)", "", "## Why, where it is not reproduced", ""] + notes
    return "\n".join(out) + "\n"
