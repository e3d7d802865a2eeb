"""The baseline's CLI subcommands ``evaluate`` and ``compare`` (parsed and dispatched by coop_envs.cli,
which checks every input before calling them)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from coop_envs.baselines.cascade import CascadePolicy
from coop_envs.baselines.config import CascadeConfig, controller_variant, load_controller_config
from coop_envs.baselines.evaluate import Policy, Rollout, mean_metrics, metrics, plot_rollouts, rollout
from coop_envs.baselines.ideal import IdealImpedanceConfig, IdealImpedancePolicy, load_ideal_config

from coop_envs.env import DEFAULT_SCENARIO, CoopImpedanceEnv
from coop_envs.errors import ConfigError
from coop_envs.params import SceneParams
from coop_envs.scenarios import ScenarioConfig, load_scenario


def _is_ideal(name_or_path: str) -> bool:
    """Controller configs ``ideal_*`` (name or file stem) drive ideal end-effectors, not the cascade."""
    return Path(name_or_path).stem.startswith("ideal")


def load_any_controller(name_or_path: str) -> CascadeConfig | IdealImpedanceConfig:
    """A cascade config, or an ideal-arm impedance config for ``ideal_*`` names."""
    return load_ideal_config(name_or_path) if _is_ideal(name_or_path) else load_controller_config(name_or_path)


def make_policy(name_or_path: str, scene: SceneParams, variant: str = "robust") -> Policy:
    """The baseline policy of a controller config for ``scene``'s arms: the cascade as ``variant``
    (:func:`controller_variant`; modelling those arms, nominally), or the ideal-arm impedance controller."""
    config = load_any_controller(name_or_path)
    if isinstance(config, IdealImpedanceConfig):
        return IdealImpedancePolicy(config, scene.n_arms)
    return CascadePolicy(controller_variant(config, variant).for_scene(scene), scene.n_arms)


def _contact_start(cfg: ScenarioConfig) -> float | None:
    return cfg.contact.ramp.start if cfg.contact is not None else None


def _run(
    scenario: str, controller: str | None, episodes: int, seed: int, arm_model: str | None = None,
    variant: str = "robust",
) -> tuple[ScenarioConfig, str, list[Rollout]]:
    """Episodes of the baseline ``controller`` (default: the scenario's own; the cascade as ``variant``) on
    ``scenario``; ``ideal_*`` controllers run on ideal end-effectors (the report's scenarios), the others on the
    default scene's arms or on ``arm_model``'s (the controller then models those arms, nominally)."""
    from tqdm import tqdm

    own = load_scenario(scenario).controller
    name = controller or own
    if _is_ideal(name) != _is_ideal(own):
        raise ConfigError(
            f"controller {name!r} does not fit scenario {scenario!r} (made for {own!r}): "
            "ideal_* controllers drive ideal end-effectors, the others arms with joints"
        )
    if _is_ideal(name) and arm_model not in (None, "ideal"):
        raise ConfigError(f"--arm-model: scenario {scenario!r} runs on ideal end-effectors, got {arm_model!r}")
    env = CoopImpedanceEnv(scenario=scenario, arm_model="ideal" if _is_ideal(name) else arm_model)
    policy = make_policy(name, env.scene, variant)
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
    cfg, name, runs = _run(args.scenario or DEFAULT_SCENARIO, args.controller, args.episodes, args.seed, args.arm_model,
                           args.variant)
    per_ep = [metrics(r, _contact_start(cfg)) for r in runs]
    summary = mean_metrics(per_ep)
    _print_table({f"{cfg.name} / {name}": summary})
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    doc = {"scenario": cfg.name, "controller": name, "variant": args.variant, "episodes": args.episodes,
           "seed": args.seed, "metrics": summary, "per_episode": per_ep}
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
        cfg, name, rs = _run(args.scenario, c, 1, args.seed, args.arm_model, args.variant)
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


