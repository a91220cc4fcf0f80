"""Statistics: Wilson intervals, paired Wilcoxon vs scipy, bootstrap ratio CI, strategy summaries."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
import scipy.stats

from regrasp_bringup.experiment.records import synthetic_record
from regrasp_bringup.experiment.stats import (
    by_group,
    failure_category,
    group_statistics,
    mcnemar_first_attempt,
    iteration_ratio,
    median_wall_time_s,
    paired_iterations,
    plan_times,
    summarize,
    summarize_all,
    wilcoxon_iterations,
    wilson_interval,
)
from regrasp_common.core.errors import InvalidInputError

PLAIN = [3, 1, 4, 2, 5, 1, 6, 2, 10, 3]
IG = [1, 1, 2, 1, 2, 1, 3, 2, 4, 1]


def _record(trial: int, strategy: str, iterations: int, *, success: bool = True, **extra: Any) -> dict[str, Any]:
    return {"trial": trial, "seed": trial, "strategy": strategy, "success": success, "iterations": iterations,
            "failure_reason": "" if success else "max_iterations"} | extra


def _paired_records(plain: list[int], ig: list[int]) -> list[dict[str, Any]]:
    return ([_record(t, "regrasp", n, success=n < 10) for t, n in enumerate(plain)]
            + [_record(t, "regrasp_ig", n) for t, n in enumerate(ig)])


def _wilson_formula(k: int, n: int, z: float) -> tuple[float, float]:
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return centre - half, centre + half


def test_wilson_interval_of_the_papers_single_attempt_rate() -> None:
    low, high = wilson_interval(7, 12)
    assert (low, high) == pytest.approx((0.3195, 0.8067), abs=5e-4)
    assert (low, high) == pytest.approx(_wilson_formula(7, 12, scipy.stats.norm.ppf(0.975)), abs=1e-9)
    assert wilson_interval(7, 12, confidence=0.9) == pytest.approx(_wilson_formula(7, 12, scipy.stats.norm.ppf(0.95)))


def test_wilson_interval_edges() -> None:
    assert wilson_interval(0, 10)[0] == pytest.approx(0.0, abs=1e-12)
    assert wilson_interval(10, 10)[1] == pytest.approx(1.0)
    assert all(math.isnan(v) for v in wilson_interval(0, 0))
    for bad in ((3, 2), (-1, 4)):
        with pytest.raises(InvalidInputError):
            wilson_interval(*bad)
    with pytest.raises(InvalidInputError):
        wilson_interval(1, 2, confidence=1.5)


def test_wilcoxon_matches_scipy_on_a_hand_example() -> None:
    result = wilcoxon_iterations(_paired_records(PLAIN, IG))
    want = scipy.stats.wilcoxon(PLAIN, IG)
    assert result.n == 10 and result.n_nonzero == 7 and result.n_excluded == 0
    assert result.statistic == pytest.approx(want.statistic)
    assert result.p_value == pytest.approx(want.pvalue)
    diffs = np.subtract(PLAIN, IG)
    assert result.median_difference == pytest.approx(np.median(diffs))
    assert result.mean_difference == pytest.approx(np.mean(diffs))
    assert 0.0 < result.p_value < 0.05


def test_wilcoxon_all_zero_differences_and_missing_strategy() -> None:
    same = wilcoxon_iterations(_paired_records([1, 2, 3], [1, 2, 3]))
    assert (same.n, same.n_nonzero, same.statistic, same.p_value, same.median_difference) == (3, 0, 0.0, 1.0, 0.0)
    assert "zero" in same.note
    missing = wilcoxon_iterations([_record(0, "regrasp", 2)])
    assert missing.n == 0 and math.isnan(missing.p_value) and "regrasp_ig" in missing.note


def test_pairs_with_zero_iterations_are_excluded() -> None:
    records = _paired_records([3, 0, 2], [1, 1, 0]) + [_record(7, "regrasp", 4)]
    pairs = paired_iterations(records)
    assert pairs.trials == (0,) and pairs.excluded == (1, 2)
    assert pairs.a.tolist() == [3.0] and pairs.b.tolist() == [1.0]
    only_excluded = wilcoxon_iterations(_paired_records([0, 2], [1, 0]))
    assert only_excluded.n == 0 and only_excluded.n_excluded == 2 and "excluded" in only_excluded.note


def test_bootstrap_ratio_contains_the_point_estimate_and_is_seeded() -> None:
    records = _paired_records(PLAIN, IG)
    result = iteration_ratio(records, resamples=2000)
    assert result.ratio == pytest.approx(np.mean(IG) / np.mean(PLAIN))
    assert result.low < result.ratio < result.high and result.method == "BCa" and result.n == 10
    assert iteration_ratio(records, resamples=2000) == result
    other = iteration_ratio(records, resamples=2000, rng=np.random.default_rng(99))
    assert other.ratio == result.ratio and (other.low, other.high) != (result.low, result.high)


def test_bootstrap_ratio_degenerate_and_tiny_inputs() -> None:
    constant = iteration_ratio(_paired_records([2, 2, 2, 2], [1, 1, 1, 1]), resamples=200)
    assert constant.ratio == 0.5 and constant.low <= 0.5 <= constant.high
    one = iteration_ratio(_paired_records([2], [1]), resamples=200)
    assert one.ratio == 0.5 and math.isnan(one.low) and "one paired" in one.note
    none = iteration_ratio([], resamples=200)
    assert math.isnan(none.ratio) and none.n == 0
    with pytest.raises(InvalidInputError):
        iteration_ratio([], resamples=0)


def test_summary_by_hand() -> None:
    nan = float("nan")
    log = [{"plan_time_s": 0.5}, {"plan_time_s": 1.5}]
    records = [
        _record(0, "regrasp", 1, epsilon=0.004, epsilon_nominal=0.008, wall_time_s=10.0, plan_time_max_s=0.2,
                iteration_log=[{"plan_time_s": 0.2}], initial_linear_error_m=0.05),
        _record(1, "regrasp", 2, epsilon=0.006, epsilon_nominal=0.008, wall_time_s=20.0, plan_time_max_s=1.5,
                iteration_log=log, initial_linear_error_m=0.07),
        _record(2, "regrasp", 10, success=False, epsilon=0.001, epsilon_nominal=0.008, wall_time_s=90.0,
                plan_time_mean_s=3.0, plan_time_max_s=4.0, initial_linear_error_m=0.06),
        _record(3, "regrasp", 0, success=False, epsilon=nan, failure_reason="timeout: perception",
                wall_time_s=nan),
        _record(0, "single", 1, epsilon=nan),
    ]
    summary = summarize(records, "regrasp")
    assert (summary.n, summary.successes, summary.first_attempt_successes, summary.successes_within) == (4, 2, 1, 2)
    assert summary.success_ci == wilson_interval(2, 4)
    assert summary.mean_iterations == pytest.approx(13 / 3) and summary.median_iterations == 2.0
    assert summary.mean_iterations_success == 1.5
    assert summary.n_epsilon == 2 and summary.epsilon_mean == pytest.approx(0.005)
    assert summary.epsilon_relative_median == pytest.approx(0.625)
    assert summary.n_plans == 4 and summary.plan_time_median_s == pytest.approx(1.0)
    assert summary.plan_time_max_s == 4.0
    assert summary.wall_time_median_s == 20.0
    assert summary.initial_linear_error_median_m == pytest.approx(0.06)
    assert math.isnan(summary.final_linear_error_median_m)
    assert dict(summary.failure_reasons) == {"max_iterations": 1, "timeout": 1}
    assert list(summarize_all(records)) == ["single", "regrasp"]
    assert math.isnan(summarize(records, "single").epsilon_mean)
    assert median_wall_time_s(records) == 20.0
    assert summarize([], "regrasp_ig").n == 0


def test_plan_times_and_failure_categories() -> None:
    assert plan_times({"iteration_log": [{"plan_time_s": 1.0}, {"plan_time_s": float("nan")}]}) == [1.0]
    assert plan_times({"plan_time_mean_s": 2.0}) == [2.0]
    assert failure_category("plan_failed: no IK") == "plan_failed" and failure_category("") == "unknown"


def test_synthetic_study_favours_ig_when_its_attempts_succeed_more() -> None:
    rng = np.random.default_rng(11)
    records = [synthetic_record(t, s, rng, per_attempt_success=p) for t in range(60)
               for s, p in (("regrasp", 0.3), ("regrasp_ig", 0.8))]
    ratio = iteration_ratio(records, resamples=1000)
    assert ratio.high < 1.0
    assert wilcoxon_iterations(records).p_value < 0.01


def test_failures_can_count_as_the_cap() -> None:
    records = [_record(0, "regrasp", 3, success=False), _record(0, "regrasp_ig", 2),
               _record(1, "regrasp", 2), _record(1, "regrasp_ig", 1, success=False),
               _record(2, "regrasp", 0, success=False), _record(2, "regrasp_ig", 1)]
    recorded = paired_iterations(records)
    assert recorded.a.tolist() == [3.0, 2.0] and recorded.b.tolist() == [2.0, 1.0] and recorded.excluded == (2,)
    capped = paired_iterations(records, failure_iterations=10)
    assert capped.a.tolist() == [10.0, 2.0] and capped.b.tolist() == [2.0, 10.0] and capped.excluded == (2,)
    assert iteration_ratio(records, failure_iterations=10, resamples=200).ratio == pytest.approx(12 / 12)
    with pytest.raises(InvalidInputError):
        paired_iterations(records, failure_iterations=0)


def _first_attempt_records(table: dict[tuple[bool, bool], int]) -> list[dict[str, Any]]:
    """Pairs by (plain won at attempt 1, IG won at attempt 1) with the given counts."""
    records, trial = [], 0
    for (plain, ig), count in table.items():
        for _ in range(count):
            records += [_record(trial, "regrasp", 1 if plain else 3), _record(trial, "regrasp_ig", 1 if ig else 2)]
            trial += 1
    return records


def test_exact_mcnemar_on_a_hand_table() -> None:
    records = _first_attempt_records({(True, True): 3, (True, False): 1, (False, True): 6, (False, False): 2})
    result = mcnemar_first_attempt(records)
    assert (result.n, result.both, result.only_a, result.only_b, result.neither) == (12, 3, 1, 6, 2)
    # Binomial(7, 1/2): P(X >= 6) = (7 + 1) / 128, two-sided doubles it.
    assert result.p_value == pytest.approx(16 / 128)
    assert result.rate_a == pytest.approx(4 / 12) and result.rate_b == pytest.approx(9 / 12)
    assert result.rate_ratio == pytest.approx(9 / 4)
    mirrored = mcnemar_first_attempt(records, a="regrasp_ig", b="regrasp")
    assert (mirrored.only_a, mirrored.only_b, mirrored.p_value) == (6, 1, result.p_value)


def test_mcnemar_edges() -> None:
    concordant = mcnemar_first_attempt(_first_attempt_records({(True, True): 2, (False, False): 3}))
    assert concordant.p_value == 1.0 and concordant.note == "no discordant pair"
    assert concordant.rate_ratio == 1.0
    never = mcnemar_first_attempt(_first_attempt_records({(False, True): 2}))
    assert math.isnan(never.rate_ratio) and never.p_value == pytest.approx(0.5) and "little power" in never.note
    # A success after several attempts is no first-attempt success; 0-iteration pairs are left out.
    records = [_record(0, "regrasp", 2), _record(0, "regrasp_ig", 1), _record(1, "regrasp", 0, success=False),
               _record(1, "regrasp_ig", 1)]
    result = mcnemar_first_attempt(records)
    assert (result.n, result.only_b, result.n_excluded) == (1, 1, 1)
    empty = mcnemar_first_attempt([])
    assert empty.n == 0 and math.isnan(empty.p_value)


def test_mean_attempts_count_failures_at_the_cap() -> None:
    records = [_record(0, "regrasp", 3, success=False), _record(1, "regrasp", 1), _record(2, "regrasp", 0,
                                                                                            success=False)]
    summary = summarize(records, "regrasp", max_iterations=10)
    assert summary.mean_iterations == pytest.approx(2.0) and summary.mean_iterations_capped == pytest.approx(5.5)
    assert summarize(records, "regrasp", failure_iterations=4).mean_iterations_capped == pytest.approx(2.5)


def test_group_statistics_are_those_of_each_groups_records() -> None:
    rng = np.random.default_rng(5)
    records = []
    for t in range(40):
        obj = ("mug", "box")[t % 2]
        for strategy, p in (("regrasp", 0.3), ("regrasp_ig", 0.8 if obj == "mug" else 0.3)):
            records.append(synthetic_record(t, strategy, rng, per_attempt_success=p) | {"object": obj})
    groups = by_group(records)
    assert list(groups) == ["miscalibrated/box", "miscalibrated/mug"]
    assert all(len(g) == 40 for g in groups.values())
    mug = group_statistics(groups["miscalibrated/mug"], resamples=500)
    box = group_statistics(groups["miscalibrated/box"], resamples=500)
    assert mug.ratio.ratio == pytest.approx(iteration_ratio(groups["miscalibrated/mug"], failure_iterations=10,
                                                            resamples=500).ratio)
    assert mug.ratio.n == box.ratio.n == 20 and mug.summaries["regrasp"].n == 20
    assert mug.ratio.high < 1.0  # IG helps on the mug only
    assert mug.wilcoxon.p_value < 0.01
    assert mug.mcnemar.rate_b > mug.mcnemar.rate_a
