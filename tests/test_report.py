"""REPORT.md's claim checks decide from metrics alone, and each of them can fail."""
import copy

import pytest

from host.study import report


def metrics(**over) -> dict:
    runs = {c: {"rms_deg": [0.1, 0.1], "max_deg": [0.2, 0.2], "final_deg": [0.05, 0.05]}
            for c in ("I.FF", "I.FF+PD", "I.full", "II.FF", "II.FF+PD", "II.FF+PD+VS")}
    m = {"runs": runs,
         "free_fall": {"creep_after_5s_deg": [1.0, 9.0], "settle_time_s": 900.0,
                       "final_torsion_deg": [0.01, 0.01], "large_motion_end_s": [3.0, 2.0],
                       "excursion_deg": [90.0, 20.0]},
         "vs_torsion_rms_err_deg": [0.001, 0.001],
         "root_locus": {"kp_stable_max_nm_per_rad": 100.0, "kp_swept_nm_per_rad": [0.01, 2e5], "kp_used_nm_per_rad": 1.3}, "torsion_rms_deg_II.FF+PD+VS": [0.1, 0.1]}
    for path, value in over.items():
        node = m
        *keys, last = path.split("__")
        for k in keys:
            node = node[k]
        node[last] = value
    return m


def test_the_paper_own_numbers_pass_the_free_fall_claims():
    results = {c.text: ok for c, ok, _ in report.evaluate(metrics())}
    assert results["Final equilibrium after about t = 900 s."]
    assert results["Creeping displacement about 1 deg (1st joint) and 9 deg (2nd joint)."]
    assert results["In the free fall the 2nd joint stops its large displacement earlier than the 1st."]


@pytest.mark.parametrize("claim_index", range(len(report.CLAIMS)))
def test_every_claim_can_fail(claim_index):
    m = metrics(free_fall__creep_after_5s_deg=[50.0, 50.0], free_fall__settle_time_s=5.0,
                free_fall__final_torsion_deg=[0.0, 0.0], free_fall__large_motion_end_s=[3.0, 2.0], free_fall__excursion_deg=[90.0, 0.1],
                vs_torsion_rms_err_deg=[1.0, 1.0], root_locus__kp_stable_max_nm_per_rad=1.0)
    # equal RMS/final everywhere: no strict ordering claim holds
    ok = report.evaluate(m)[claim_index][1]
    assert not ok, report.CLAIMS[claim_index].text


def test_best_of_three_must_beat_both_others():
    m = metrics()
    m["runs"]["I.full"]["rms_deg"] = [0.05, 0.05]
    m["runs"]["I.FF"]["rms_deg"] = [0.01, 0.01]       # better than I.full: the claim fails
    by_text = {c.text: ok for c, ok, _ in report.evaluate(m)}
    assert not by_text["The full Control I has the highest accuracy of the three."]


def test_orderings_follow_the_measured_numbers():
    m = metrics()
    m2 = copy.deepcopy(m)
    m2["runs"]["I.full"]["rms_deg"] = [0.01, 0.01]   # below I.FF+PD and I.FF (0.1)
    by_text = {c.text: ok for c, ok, _ in report.evaluate(m2)}
    assert by_text["The full Control I has the highest accuracy of the three."]
    assert not {c.text: ok for c, ok, _ in report.evaluate(m)}["The full Control I has the highest accuracy of the three."]
