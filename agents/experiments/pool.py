"""Pool the episodes of several ``coop-envs evaluate --policy residual`` runs (e.g. two seed sets) per
mismatch and print the agent against every baseline with evaluate's statistics (IQM and mean with
95% bootstrap CIs, probability of improvement on paired episodes, early-end and settling rates:
:func:`coop_envs.agents.evaluate.summarize`) over the pooled episodes; with several mismatch
configs also all of them together, one bootstrap stratum per config.

Run: ``coop-envs experiment pool OUT_A/evaluation.json OUT_B/evaluation.json [...]
[--exclude-seeds S ...]``. The runs must evaluate the same model and scenario on disjoint seeds;
``--exclude-seeds`` leaves those episodes out (to see how much single episodes carry a mean).

``--training-seeds``: the runs are instead several models (the training seeds of one design) on the
same episodes. Per mismatch and whole-episode metric: the IQM of the agents' episodes pooled over
models x episodes, each baseline's IQM, the relative improvement of the pooled IQM over each baseline
and the probability of improvement (over models and paired episodes), with 95% bootstrap intervals
that resample the *episodes* (plants), each with all the models' results on it: the models share the
plants, so resampling models x episodes as independent pairs would count each plant once per model
(:func:`coop_envs.agents.stats.stratified_intervals`, one stratum); and each model's own IQM gain.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
from coop_envs.agents.evaluate import PRIMARY_METRICS, print_summary, stratified_summary, summarize
from coop_envs.agents.stats import Indices, better_score, iqm, relative_change, stratified_intervals


def pooled(paths: list[Path], exclude: frozenset[int] = frozenset()) -> dict[str, dict[str, Any]]:
    """Mismatch name -> all runs' episodes of it but those with a seed in ``exclude`` (``per_episode``)
    and their summary (checked: same model and scenario, no seed twice)."""
    docs = [json.loads(p.read_text()) for p in paths]
    out: dict[str, dict[str, Any]] = {}
    for name in docs[0]:
        runs = [d[name] for d in docs if name in d]
        keys = {(r["model"], r["scenario"]) for r in runs}
        seeds = [s for r in runs for s in r["seeds"]]
        if len(keys) != 1 or len(set(seeds)) != len(seeds):
            raise SystemExit(f"{name}: expected one model and scenario on disjoint seeds, got {sorted(keys)}")
        kept = [s not in exclude for s in seeds]
        episodes = {policy: [ep for r in runs for ep in r["per_episode"][policy]] for policy in runs[0]["per_episode"]}
        episodes = {policy: [ep for ep, k in zip(eps, kept, strict=True) if k] for policy, eps in episodes.items()}
        out[name] = {"scenario": runs[0]["scenario"], "episodes": sum(kept), "per_episode": episodes,
                     "summary": summarize(episodes)}
    return out


def across_models(paths: list[Path]) -> dict[str, dict[str, Any]]:
    """Mismatch name -> metric -> the pooled comparison of ``--training-seeds`` (module docstring); the
    runs must hold the same scenario, seeds and baselines, and distinct models."""
    docs = [json.loads(p.read_text()) for p in paths]
    out: dict[str, dict[str, Any]] = {}
    for name in docs[0]:
        runs = [d[name] for d in docs]
        if len({r["model"] for r in runs}) != len(runs) or len({(r["scenario"], tuple(r["seeds"])) for r in runs}) != 1:
            raise SystemExit(f"{name}: expected distinct models on the same scenario and seeds")
        baselines = [p for p in runs[0]["per_episode"] if p != "agent"]
        for b in baselines:  # the classical controllers are deterministic on a seed: the runs agree
            if any(r["per_episode"][b] != runs[0]["per_episode"][b] for r in runs):
                raise SystemExit(f"{name}: baseline {b} differs between the runs")
        out[name] = {}
        for m in (*PRIMARY_METRICS, "terminated"):
            agent = np.array([[ep[m] for ep in r["per_episode"]["agent"]] for r in runs], dtype=float)
            base = np.array([[ep[m] for ep in runs[0]["per_episode"][b]] for b in baselines], dtype=float)
            out[name][m] = _pooled_comparison(agent, base, baselines, m != "terminated")
    return out


def _pooled_comparison(agent: Any, base: Any, baselines: list[str], compared: bool) -> dict[str, Any]:
    """``agent`` (models, episodes), ``base`` (baselines, episodes): the agent's pooled IQM (rates: mean),
    each baseline's, and per baseline the gain of the IQM and P(agent better), episodes resampled."""
    stat = iqm if compared else (lambda x: x.mean(axis=-1))

    def statistic(parts: list[Indices]) -> Any:
        idx = parts[0]
        a = np.moveaxis(agent[:, idx], 0, -2).reshape(*idx.shape[:-1], -1)  # (..., models * episodes)
        b = base[:, idx]  # (baselines, ..., episodes)
        rows = [stat(a)[None], stat(b)]
        if compared:
            rows.append(relative_change(rows[0], rows[1], False))
            rows.append(better_score(agent[:, None][..., idx], b[None], False).mean(axis=(0, -1)))
        return np.concatenate(rows)

    keys = ["agent", *baselines]
    if compared:
        keys += [f"gain/{b}" for b in baselines] + [f"p/{b}" for b in baselines]
    res = stratified_intervals([np.arange(agent.shape[1])], statistic, keys)
    per_model = {}
    if compared:
        per_model = {b: [float(relative_change(iqm(a), iqm(base[k]), False)) for a in agent]
                     for k, b in enumerate(baselines)}
    return {"intervals": res, "per_model_gain": per_model, "models": agent.shape[0], "episodes": agent.shape[1]}


def print_across_models(docs: dict[str, dict[str, Any]]) -> None:
    for name, metrics in docs.items():
        for m, c in metrics.items():
            r = c["intervals"]
            print(f"\n== {name}: {m}, {c['models']} models x {c['episodes']} episodes ==")
            print(f"  agent (pooled)       {r['agent'][0]:.4g} [{r['agent'][1][0]:.4g}, {r['agent'][1][1]:.4g}]")
            for b in (k for k in r if "/" not in k and k != "agent"):
                row = f"  {b:<20} {r[b][0]:.4g} [{r[b][1][0]:.4g}, {r[b][1][1]:.4g}]"
                if f"gain/{b}" in r:
                    g, p = r[f"gain/{b}"], r[f"p/{b}"]
                    per = ", ".join(f"{100 * x:+.1f}" for x in c["per_model_gain"][b])
                    row += (f"   gain {100 * g[0]:+.1f}% [{100 * g[1][0]:+.1f}, {100 * g[1][1]:+.1f}]"
                            f"   P(better) {p[0]:.2f} [{p[1][0]:.2f}, {p[1][1]:.2f}]   per model {per}")
                print(row)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="coop-envs experiment pool", description=__doc__.splitlines()[0])
    parser.add_argument("evaluations", nargs="+", type=Path)
    parser.add_argument("--exclude-seeds", nargs="+", type=int, default=[], help="episodes (reset seeds) to leave out")
    parser.add_argument("--training-seeds", action="store_true",
                        help="the runs are several models (training seeds of one design) on the same episodes")
    args = parser.parse_args(argv)
    if args.training_seeds:
        print_across_models(across_models(args.evaluations))
        return
    docs = pooled(args.evaluations, frozenset(args.exclude_seeds))
    for name, doc in docs.items():
        print_summary(f"{name} / {doc['scenario']}: {doc['episodes']} episodes", doc["summary"])
    if len(docs) > 1:
        print_summary(f"all {len(docs)} mismatch configs (one bootstrap stratum per config)", stratified_summary(docs))


if __name__ == "__main__":
    main()
