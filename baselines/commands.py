"""The baseline's CLI subcommands ``evaluate`` and ``compare`` (wired in coop_envs.cli)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
from coop_envs.baselines.cascade import CascadePolicy
from coop_envs.baselines.config import load_controller_config
from coop_envs.baselines.evaluate import Rollout, mean_metrics, metrics, plot_rollouts, rollout

from coop_envs.env import DEFAULT_SCENARIO, CoopImpedanceEnv
from coop_envs.errors import CoopEnvsError
from coop_envs.scenarios import ScenarioConfig


def _contact_start(cfg: ScenarioConfig) -> float | None:
    return cfg.contact.ramp.start if cfg.contact is not None else None


def _run(
    scenario: str, controller: str | None, episodes: int, seed: int, arm_model: str | None = None
) -> tuple[ScenarioConfig, str, list[Rollout]]:
    """Episodes of the cascade with ``controller`` (default: the scenario's own) on ``scenario``, on the
    default scene's arms or on ``arm_model``'s (the controller then models those arms, nominally)."""
    from tqdm import tqdm

    env = CoopImpedanceEnv(scenario=scenario, arm_model=arm_model)
    name = controller or env.scenario.controller
    policy = CascadePolicy(load_controller_config(name).for_scene(env.scene), env.n_arms)
    runs = [rollout(env, policy, seed + k) for k in tqdm(range(episodes), desc=f"{scenario} / {name}", unit="ep")]
    env.close()
    return env.scenario, name, runs


def _print_table(rows: dict[str, dict[str, float]]) -> None:
    names = list(rows)
    keys = list(next(iter(rows.values())))
    width = max(len(k) for k in keys)
    print(f"{'metric':<{width}}  " + "  ".join(f"{n:>22}" for n in names))
    for k in keys:
        print(f"{k:<{width}}  " + "  ".join(f"{rows[n][k]:>22.6g}" for n in names))


def cmd_evaluate(args: argparse.Namespace) -> int:
    """Evaluate the cascade on a scenario: metrics table, metrics.json, timeseries.npz, figure.png."""
    if args.policy == "residual":
        from coop_envs.agents.evaluate import cmd_evaluate_agent

        if args.arm_model not in (None, "philips"):
            raise CoopEnvsError(f"--arm-model: the residual agents expect 'philips', got {args.arm_model!r}")
        return cmd_evaluate_agent(args)
    cfg, name, runs = _run(args.scenario or DEFAULT_SCENARIO, args.controller, args.episodes, args.seed, args.arm_model)
    per_ep = [metrics(r, _contact_start(cfg)) for r in runs]
    summary = mean_metrics(per_ep)
    _print_table({f"{cfg.name} / {name}": summary})
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    doc = {"scenario": cfg.name, "controller": name, "episodes": args.episodes, "seed": args.seed,
           "metrics": summary, "per_episode": per_ep}
    (out / "metrics.json").write_text(json.dumps(doc, indent=2, allow_nan=True))
    np.savez(out / "timeseries.npz", **runs[0].arrays())
    fig = f"thesis fig. {cfg.thesis_figure}: " if cfg.thesis_figure else ""
    plot_rollouts({name: runs[0]}, f"{fig}{cfg.description}", out / "figure.png")
    print(f"wrote {out / 'metrics.json'}, {out / 'timeseries.npz'}, {out / 'figure.png'}")
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    """Overlay several controller configs on one scenario (e.g. thesis fig. 5.5)."""
    runs: dict[str, Rollout] = {}
    table: dict[str, dict[str, float]] = {}
    cfg: ScenarioConfig | None = None
    for c in args.configs:
        cfg, name, rs = _run(args.scenario, c, 1, args.seed, args.arm_model)
        runs[name] = rs[0]
        table[name] = {k: float(v) for k, v in metrics(rs[0], _contact_start(cfg)).items()}
    assert cfg is not None
    _print_table(table)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "compare.json").write_text(json.dumps({"scenario": cfg.name, "metrics": table}, indent=2))
    plot_rollouts(runs, f"{cfg.name}: {' vs '.join(runs)}", out / "compare.png")
    print(f"wrote {out / 'compare.json'}, {out / 'compare.png'}")
    return 0


def add_parsers(sub: Any) -> None:
    """Register evaluate and compare on an argparse subparsers object."""
    p = sub.add_parser("evaluate", help="run the cascade baseline on a scenario, print and save metrics")
    p.add_argument("--scenario", default=None,
                   help=f"scenario name or YAML (default: {DEFAULT_SCENARIO}; residual: the agent's training scenario)")
    p.add_argument("--policy", default="cascade", choices=["cascade", "residual"],
                   help="cascade (default), or residual: a trained agent (--model) against the cascade")
    p.add_argument("--model", default=None,
                   help="residual: the agent's model.zip (from coop-envs train); its run's config.yaml sets the env")
    p.add_argument("--mismatch", nargs="+", default=["randomized_heldout"],
                   help="residual: mismatch config name(s) (configs/mismatch/) or YAML path(s); held-out episodes")
    p.add_argument("--controller", default=None,
                   help="controller config name or YAML (default: the scenario's; residual: the agent's base)")
    p.add_argument("--episodes", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="out/evaluate")
    p.add_argument("--arm-model", default=None, choices=["philips", "panda", "ur5"],
                   help="the arms (default: the scene's, Philips); panda and ur5 need the [robots] extra")
    p.set_defaults(func=cmd_evaluate)
    p = sub.add_parser("compare", help="overlay controller configs on one scenario")
    p.add_argument("--scenario", default=DEFAULT_SCENARIO)
    p.add_argument("--configs", nargs="+", required=True)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="out/compare")
    p.add_argument("--arm-model", default=None, choices=["philips", "panda", "ur5"],
                   help="the arms (default: the scene's, Philips)")
    p.set_defaults(func=cmd_compare)
