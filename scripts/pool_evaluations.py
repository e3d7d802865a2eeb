"""Pool the episodes of several ``coop-envs evaluate --policy residual`` runs (e.g. two seed sets) per
mismatch and print the agent against every baseline with evaluate's statistics (IQM and mean with
95% bootstrap CIs, probability of improvement on paired episodes, early-end and settling rates:
:func:`coop_envs.agents.evaluate.summarize`) over the pooled episodes; with several mismatch
configs also all of them together, one bootstrap stratum per config.

Run: ``python scripts/pool_evaluations.py OUT_A/evaluation.json OUT_B/evaluation.json [...]
[--exclude-seeds S ...]``. The runs must evaluate the same model and scenario on disjoint seeds;
``--exclude-seeds`` leaves those episodes out (to see how much single episodes carry a mean).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from coop_envs.agents.evaluate import print_summary, stratified_summary, summarize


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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("evaluations", nargs="+", type=Path)
    parser.add_argument("--exclude-seeds", nargs="+", type=int, default=[], help="episodes (reset seeds) to leave out")
    args = parser.parse_args()
    docs = pooled(args.evaluations, frozenset(args.exclude_seeds))
    for name, doc in docs.items():
        print_summary(f"{name} / {doc['scenario']}: {doc['episodes']} episodes", doc["summary"])
    if len(docs) > 1:
        print_summary(f"all {len(docs)} mismatch configs (one bootstrap stratum per config)", stratified_summary(docs))


if __name__ == "__main__":
    main()
