"""Robust statistics of evaluation episodes, the way RL results are now reported (Agarwal et al. 2021,
"Deep RL at the edge of the statistical precipice", the ``rliable`` library): the interquartile mean
(IQM) with stratified-bootstrap 95% confidence intervals, and the probability of improvement.

Definitions (docs/statistics.md gives them with the evaluation's metrics):

- **IQM**: the mean of the middle 50% of the values, ``scipy.stats.trim_mean(x, 0.25)`` (25% cut at
  each end; rliable's ``aggregate_iqm`` is the same function). Unlike the mean it is not decided
  by the few episodes that end early, and unlike the median it uses half the data.
- **Stratified bootstrap**: the episodes fall into strata (one per mismatch config when several
  are pooled; a single stratum otherwise); a resample draws, within each stratum, as many episodes
  as it holds, with replacement. Percentile interval of :data:`RESAMPLES` resamples, vectorised
  through ``scipy.stats.bootstrap`` (the statistic receives every resample at once). The
  resampling is over episode *indices*, so that paired statistics (agent and baseline on the same
  episode) keep their pairs. A stratum of one episode is its own resample; when every stratum
  holds a single episode the interval is the point (nothing to resample).
- **Probability of improvement** of A over B on paired episodes (same reset seed, hence the same
  plant draw): the mean over episodes of 1 when A's value is better than B's, 1/2 on a tie,
  0 otherwise, averaged with equal weight over strata. This is rliable's
  ``probability_of_improvement`` with the pairing used: rliable compares every run of A with every
  run of B (a Mann-Whitney statistic), here the episodes are paired by construction.
- **Relative improvement** of A over B: 1 - stat(A) / stat(B) for errors (stat the mean or the IQM;
  positive = A lower), (stat(A) - stat(B)) / |stat(B)| for a return; a paired bootstrap interval.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import scipy.stats
from numpy.typing import NDArray

RESAMPLES = 10_000
CONFIDENCE = 0.95
Indices = NDArray[np.intp]
# A statistic of resampled episode indices: a list (one per stratum) of (..., n_s) index arrays ->
# the statistic per resample (...,).
IndexStatistic = Callable[[list[Indices]], NDArray[np.float64]]


def iqm(x: NDArray[np.float64], axis: int = -1) -> NDArray[np.float64]:
    """The interquartile mean along ``axis``: the mean of the values between the 25th and 75th
    percentiles (``scipy.stats.trim_mean(x, 0.25)``)."""
    return np.asarray(scipy.stats.trim_mean(x, 0.25, axis=axis))


def strata_indices(labels: Sequence[object]) -> list[Indices]:
    """The episode indices of each stratum, strata in order of first appearance of their label."""
    order: dict[object, list[int]] = {}
    for i, label in enumerate(labels):
        order.setdefault(label, []).append(i)
    return [np.asarray(v, np.intp) for v in order.values()]


def stratified_intervals(
    strata: list[Indices], statistic: IndexStatistic, names: list[Any], seed: int = 0
) -> dict[Any, tuple[float, tuple[float, float]]]:
    """The values of a vector ``statistic`` on the data and their 95% stratified percentile-bootstrap
    intervals (see the module docstring), from one vectorised ``scipy.stats.bootstrap`` call.

    ``strata``: the episode indices of each stratum; ``statistic`` maps a list with one index array
    per stratum (the resampled ones, shape (..., n_s); single-episode strata as they are) to the
    statistics per resample, shape (len(names), ...). Returns name -> (value, (low, high)); a
    statistic that is NaN on the data gets the interval (nan, nan).
    """
    point = statistic(strata)
    free = [k for k, s in enumerate(strata) if len(s) >= 2]
    if not free:
        lo = hi = point
    else:

        def on_resamples(*parts: Indices, axis: int = -1) -> NDArray[np.float64]:
            batch = parts[0].shape[:-1]
            full = [np.broadcast_to(s, (*batch, len(s))) for s in strata]
            for k, p in zip(free, parts, strict=True):
                full[k] = p
            return statistic(full)

        # NaN statistics (a ratio over a zero base) give NaN intervals; scipy then warns about "BCa" even
        # for the percentile method: that case is handled below (a NaN value, a NaN interval).
        with np.errstate(invalid="ignore", divide="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", scipy.stats.DegenerateDataWarning)
            res = scipy.stats.bootstrap(
                tuple(strata[k] for k in free), on_resamples, n_resamples=RESAMPLES, vectorized=True, axis=-1,
                method="percentile", confidence_level=CONFIDENCE, rng=np.random.default_rng(seed),
            )
        lo, hi = res.confidence_interval
    out = {}
    for k, n in enumerate(names):
        ok = bool(np.isfinite(point[k]))
        ci = (float(lo[k]), float(hi[k])) if ok else (float("nan"), float("nan"))
        out[n] = (float(point[k]), ci)
    return out


def _cells(results: dict[str, tuple[float, tuple[float, float]]], n: int) -> dict[str, object]:
    """``{"mean": .., "ci95": .., OTHER: .., "OTHER_ci95": .., "n": n}`` from :func:`stratified_intervals`'s results."""
    out: dict[str, object] = {}
    for name, (value, ci) in results.items():
        out[name] = value
        out["ci95" if name == "mean" else f"{name}_ci95"] = ci
    return out | {"n": n}


def _finite(strata: list[Indices], ok: NDArray[np.bool_]) -> list[Indices]:
    """``strata`` restricted to the episodes where ``ok``, empty strata dropped."""
    kept = [s[ok[s]] for s in strata]
    return [s for s in kept if len(s)]


def location(values: NDArray[np.float64], strata: list[Indices], seed: int = 0) -> dict[str, object]:
    """Mean and IQM of ``values`` over the episodes of ``strata`` (non-finite values left out), each
    with its stratified bootstrap 95% CI, and the count ``n``."""
    strata = _finite(strata, np.isfinite(values))
    if not strata:
        nan2 = (float("nan"), float("nan"))
        return {"mean": float("nan"), "ci95": nan2, "iqm": float("nan"), "iqm_ci95": nan2, "n": 0}
    return compare_all(values[None], ["x"], strata, higher_is_better=False, comparisons=False, seed=seed)[0]["x"]


def relative_change(a: NDArray[np.float64], b: NDArray[np.float64], higher_is_better: bool) -> NDArray[np.float64]:
    """The relative improvement of statistic ``a`` over ``b`` (see the module docstring); NaN where b = 0."""
    with np.errstate(divide="ignore", invalid="ignore"):
        out = (a - b) / np.abs(b) if higher_is_better else 1.0 - a / b
    return np.where(b != 0, out, np.nan)


def better_score(a: NDArray[np.float64], b: NDArray[np.float64], higher_is_better: bool) -> NDArray[np.float64]:
    """Per paired episode: 1 where ``a`` is better than ``b``, 1/2 on a tie, 0 where worse."""
    wins = a > b if higher_is_better else a < b
    return wins + 0.5 * (a == b)


def paired_comparison(
    a: NDArray[np.float64], b: NDArray[np.float64], strata: list[Indices], higher_is_better: bool = False,
    seed: int = 0,
) -> dict[str, object] | None:
    """A against B on paired episodes (episodes where either value is non-finite are left out):
    the relative improvement of the mean (``mean``, ``ci95``) and of the IQM (``iqm``, ``iqm_ci95``),
    the probability of improvement (``probability``, ``probability_ci95``), and the pair count ``n``;
    None without a finite pair."""
    strata = _finite(strata, np.isfinite(a) & np.isfinite(b))
    if not strata:
        return None
    return compare_all(np.stack([a, b]), ["a", "b"], strata, higher_is_better, comparisons=True, seed=seed)[1]["b"]


def compare_all(
    cols: NDArray[np.float64], names: list[str], strata: list[Indices], higher_is_better: bool, comparisons: bool,
    seed: int = 0,
) -> tuple[dict[str, dict[str, object]], dict[str, dict[str, object]]]:
    """One metric of several policies (``cols``: (policies, episodes), finite on the episodes of
    ``strata``): the :func:`location` of each policy and, with ``comparisons``, policy 0's
    :func:`paired_comparison` over each other one, all from the same resamples in one bootstrap call,
    each policy's mean and IQM computed once per resample (the same values as separate calls: same
    seed, same episodes)."""
    scores = better_score(cols[:1], cols[1:], higher_is_better)  # (policies - 1, episodes)

    def statistic(parts: list[Indices]) -> NDArray[np.float64]:
        v = np.concatenate([cols[:, p] for p in parts], axis=-1)  # (policies, ..., n)
        means, iqms = v.mean(axis=-1), iqm(v)
        rows = [means, iqms]
        if comparisons:
            rows += [relative_change(means[:1], means[1:], higher_is_better),
                     relative_change(iqms[:1], iqms[1:], higher_is_better),
                     np.mean([scores[:, p].mean(axis=-1) for p in parts], axis=0)]
        return np.concatenate(rows)

    keys = [(n, "location", "mean") for n in names] + [(n, "location", "iqm") for n in names]
    if comparisons:
        keys += [(n, "over", s) for s in ("mean", "iqm", "probability") for n in names[1:]]
    results = stratified_intervals(strata, statistic, keys, seed)
    n = sum(map(len, strata))

    def cells(name: str, kind: str) -> dict[str, object]:
        return _cells({key[2]: v for key, v in results.items() if key[:2] == (name, kind)}, n)

    over = {name: cells(name, "over") for name in names[1:]} if comparisons else {}
    return {name: cells(name, "location") for name in names}, over

def as_rate(cell: dict[str, object]) -> dict[str, object]:
    """A :func:`location` of 0/1 values as a rate: the fraction (``mean``), its ``ci95`` and ``n``."""
    return {k: cell[k] for k in ("mean", "ci95", "n")}

def mean_interval(values: NDArray[np.float64], seed: int = 0) -> tuple[float, float]:
    """The 95% bootstrap interval of the mean of ``values`` (one stratum; finite values expected)."""
    values = np.asarray(values, dtype=float)
    return location(values, [np.arange(values.size)], seed)["ci95"]  # type: ignore[return-value]
