"""The robust statistics of coop-envs evaluate (coop_envs.agents.stats, evaluate.summarize) against
independent computations and exact identities; no physics (fast)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.stats
from coop_envs.agents.evaluate import METRICS, PRIMARY_METRICS, RATE_METRICS, settled, summarize
from coop_envs.agents.stats import (
    as_rate,
    compare_all,
    iqm,
    location,
    mean_interval,
    paired_comparison,
    strata_indices,
)


def one(n: int) -> list[np.ndarray]:
    return [np.arange(n)]


def test_iqm_is_the_mean_of_the_middle_half() -> None:
    """IQM of 0..7 is the mean of 2..5; on a random sample it equals scipy's 25% trimmed mean and
    the mean of the sorted sample's middle half."""
    assert iqm(np.arange(8.0)) == pytest.approx(3.5)
    x = np.random.default_rng(3).lognormal(size=40)
    assert iqm(x) == pytest.approx(scipy.stats.trim_mean(x, 0.25))
    assert iqm(x) == pytest.approx(np.sort(x)[10:30].mean())
    assert location(x, one(40))["iqm"] == pytest.approx(np.sort(x)[10:30].mean())


def test_iqm_ignores_a_few_outliers_the_mean_does_not() -> None:
    """Two episodes of 20 with a 100x error (early ends) move the mean, not the IQM."""
    x = np.r_[np.full(18, 1.0), 100.0, 100.0]
    s = location(x, one(20))
    assert s["iqm"] == 1.0 and s["mean"] == pytest.approx(10.9)


def test_mean_interval_matches_the_normal_approximation() -> None:
    """The bootstrap 95% CI of the mean of 400 normal values is within 10% of mean +- 1.96 s / sqrt(n)."""
    x = np.random.default_rng(0).normal(2.0, 1.0, 400)
    lo, hi = mean_interval(x)
    half = 1.96 * x.std(ddof=1) / np.sqrt(x.size)
    assert lo < x.mean() < hi
    assert (hi - lo) / 2 == pytest.approx(half, rel=0.1)
    assert (lo + hi) / 2 == pytest.approx(x.mean(), abs=0.1 * half)


def test_stratified_bootstrap_keeps_each_stratum_size() -> None:
    """Two strata of constant values (0 and 1, ten episodes each): every stratified resample has mean
    exactly 1/2, so the CI is the point; pooled into one stratum it is not."""
    x = np.r_[np.zeros(10), np.ones(10)]
    strata = strata_indices(["a"] * 10 + ["b"] * 10)
    assert [s.tolist() for s in strata] == [list(range(10)), list(range(10, 20))]
    s = location(x, strata)
    assert s["mean"] == 0.5 and s["ci95"] == (0.5, 0.5)
    lo, hi = location(x, one(20))["ci95"]
    assert lo < 0.5 < hi


def test_paired_comparison_dominating_method() -> None:
    """A below B on every paired episode: probability of improvement 1 (CI [1, 1]); A = 0.9 B
    exactly: a 10% improvement of mean and IQM in every paired resample (CI the point); B against A: 0."""
    b = np.random.default_rng(1).uniform(1.0, 3.0, 30)
    a = 0.9 * b
    c = paired_comparison(a, b, one(30))
    assert c is not None and c["n"] == 30
    assert c["probability"] == 1.0 and c["probability_ci95"] == (1.0, 1.0)
    assert c["mean"] == pytest.approx(0.1) and c["ci95"] == pytest.approx((0.1, 0.1))
    assert c["iqm"] == pytest.approx(0.1) and c["iqm_ci95"] == pytest.approx((0.1, 0.1))
    reverse = paired_comparison(b, a, one(30))
    assert reverse is not None and reverse["probability"] == 0.0


def test_paired_probability_counts_ties_half_and_uses_pairs() -> None:
    """P(improvement) is the mean of 1 (better), 1/2 (tie), 0 (worse) over paired episodes, with the
    direction of the return (higher is better); episodes with a NaN on either side are left out."""
    a = np.array([1.0, 2.0, 3.0, 4.0, np.nan])
    b = np.array([2.0, 2.0, 1.0, 5.0, 1.0])
    c = paired_comparison(a, b, one(5))
    assert c is not None and c["n"] == 4 and c["probability"] == pytest.approx((1 + 0.5 + 0 + 1) / 4)
    ret = paired_comparison(a, b, one(5), higher_is_better=True)
    assert ret is not None and ret["probability"] == pytest.approx((0 + 0.5 + 1 + 0) / 4)
    assert ret["mean"] == pytest.approx((a[:4].mean() - b[:4].mean()) / abs(b[:4].mean()))
    assert paired_comparison(np.full(3, np.nan), b[:3], one(3)) is None


def test_single_episode_and_undefined_statistics() -> None:
    """One episode: the interval is the point (nothing to resample); a ratio over a zero base is NaN with a NaN CI."""
    s = location(np.array([2.5]), one(1))
    assert s["mean"] == s["iqm"] == 2.5 and s["ci95"] == (2.5, 2.5) and s["n"] == 1
    c = paired_comparison(np.array([1.0, 2.0]), np.zeros(2), one(2))
    assert c is not None and np.isnan(c["mean"]) and all(np.isnan(c["ci95"]))
    assert location(np.full(3, np.nan), one(3))["n"] == 0


def test_settled_definition() -> None:
    """Settled: error <= 5% of the command at every step of the window; NaN without a command there."""
    cmd = np.r_[np.zeros(5), np.full(10, 5.0)]
    err = np.r_[np.zeros(5), np.full(10, 0.2)]
    assert settled(err, cmd, 10) == 1.0
    err[-1] = 0.26
    assert settled(err, cmd, 10) == 0.0
    assert np.isnan(settled(err, cmd, 11))


def synthetic_runs(episodes: int) -> dict[str, list[dict[str, float]]]:
    """Per-episode metrics of an agent 20% below a baseline on every error, and an equal baseline."""
    rng = np.random.default_rng(2)
    base = [{m: float(rng.uniform(1, 2)) for m in METRICS} for _ in range(episodes)]
    for ep in base:
        ep["terminated"], ep["contact_force_settled"] = float(rng.uniform() < 0.3), float(rng.uniform() < 0.5)
    agent = [{m: (0.8 * v if m not in (*RATE_METRICS, "duration", "episode_return") else v) for m, v in ep.items()}
             for ep in base]
    return {"agent": agent, "cascade": base, "cascade_pi": [dict(ep) for ep in agent]}


def test_summary_json_shape() -> None:
    """summarize: whole-episode metrics first; per policy IQM / mean with CIs (rates: the fraction);
    the agent's IQM / mean improvement and probability of improvement over each baseline; JSON-able."""
    runs = synthetic_runs(12)
    s = summarize(runs, progress=False)
    assert tuple(s)[:2] == PRIMARY_METRICS and set(s) == set(METRICS)
    f = s["contact_force_error_rms_horizon"]
    assert set(f["agent"]) == {"mean", "ci95", "iqm", "iqm_ci95", "n"} and f["agent"]["n"] == 12
    assert set(f["improvement_over"]) == {"cascade", "cascade_pi"}
    over = f["improvement_over"]["cascade"]
    assert set(over) == {"mean", "ci95", "iqm", "iqm_ci95", "probability", "probability_ci95", "n"}
    assert over["probability"] == 1.0 and over["iqm"] == pytest.approx(0.2) and f["improvement"] == over["mean"]
    assert f["improvement_over"]["cascade_pi"]["probability"] == 0.5  # identical episodes: all ties
    for m in RATE_METRICS:
        assert set(s[m]["agent"]) == {"mean", "ci95", "n"} and "improvement_over" not in s[m]
    assert s["terminated"]["agent"]["mean"] == pytest.approx(np.mean([ep["terminated"] for ep in runs["cascade"]]))
    assert "improvement_over" not in s["duration"]
    assert as_rate(location(np.array([0.0, 1.0, 1.0, 1.0]), one(4)))["mean"] == 0.75
    json.loads(json.dumps(s))


def test_summary_strata() -> None:
    """summarize with strata: the episode counts add up and the point estimates are the pooled ones."""
    runs = synthetic_runs(10)
    s = summarize(runs, strata=["x"] * 4 + ["y"] * 6, progress=False)
    cell = s["internal_wrench_error_rms_horizon"]["cascade"]
    values = np.array([ep["internal_wrench_error_rms_horizon"] for ep in runs["cascade"]])
    assert cell["n"] == 10 and cell["mean"] == pytest.approx(values.mean())
    assert cell["iqm"] == pytest.approx(iqm(values))


def test_joint_call_equals_separate_calls() -> None:
    """compare_all (one bootstrap call for every policy and pair) gives the separate calls' results to
    round-off: the same seed resamples the same episodes."""
    rng = np.random.default_rng(4)
    cols = rng.uniform(1, 2, (3, 9))
    strata = strata_indices([0] * 4 + [1] * 5)
    per, over = compare_all(cols, ["a", "b", "c"], strata, higher_is_better=False, comparisons=True)
    pairs = ((per["b"], location(cols[1], strata)), (over["c"], paired_comparison(cols[0], cols[2], strata)))
    for joint, separate in pairs:
        assert separate is not None and set(joint) == set(separate)
        for key, value in separate.items():
            assert joint[key] == pytest.approx(value, rel=1e-12, abs=1e-15), key
