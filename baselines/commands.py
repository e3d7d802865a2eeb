"""The baseline's CLI subcommands: ``evaluate``, ``compare`` and ``bench`` (wired in coop_envs.cli)."""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
from coop_envs.baselines.cascade import CascadePolicy
from coop_envs.baselines.config import load_controller_config
from coop_envs.baselines.evaluate import Rollout, mean_metrics, metrics, plot_rollouts, rollout

from coop_envs.env import DEFAULT_SCENARIO, CoopImpedanceEnv
from coop_envs.scenarios import ScenarioConfig


def _contact_start(cfg: ScenarioConfig) -> float | None:
    return cfg.contact.ramp.start if cfg.contact is not None else None


def _run(scenario: str, controller: str | None, episodes: int, seed: int) -> tuple[ScenarioConfig, str, list[Rollout]]:
    """Episodes of the cascade with ``controller`` (default: the scenario's own) on ``scenario``."""
    from tqdm import tqdm

    env = CoopImpedanceEnv(scenario=scenario)
    name = controller or env.scenario.controller
    policy = CascadePolicy(load_controller_config(name), env.n_arms)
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

        return cmd_evaluate_agent(args)
    cfg, name, runs = _run(args.scenario, args.controller, args.episodes, args.seed)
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
        cfg, name, rs = _run(args.scenario, c, 1, args.seed)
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


def _timeit(fn: Any, n: int) -> np.ndarray:
    out = np.empty(n)
    for k in range(n):
        t0 = time.perf_counter()
        fn()
        out[k] = time.perf_counter() - t0
    return out


def cmd_bench(args: argparse.Namespace) -> int:
    """Raw mj_step, env.step (zero action), controller per call, controller + env, as ratios."""
    import mujoco

    env = CoopImpedanceEnv(scenario=DEFAULT_SCENARIO)
    policy = CascadePolicy(load_controller_config(env.scenario.controller), env.n_arms)
    n = args.steps
    env.reset(seed=0)
    m, d = env.physics.model, env.physics.data
    state = (d.qpos.copy(), d.qvel.copy())

    def raw() -> None:
        mujoco.mj_step(m, d)

    raw_t = _timeit(raw, n)
    d.qpos[:], d.qvel[:] = state
    zero = np.zeros(env.action_space.shape, np.float32)

    def env_zero() -> None:
        if env.step(zero)[2]:
            env.reset(seed=0)

    env.reset(seed=0)
    env_t = _timeit(env_zero, min(n, 300))  # zero torque: the arms fall; reset when terminated
    obs_box = [env.reset(seed=0)[0]]
    policy.act(obs_box[0])  # warm-up: loads the compiled kernel (JIT cache) outside the timing
    policy.reset()
    ctrl_t = np.empty(n)
    step_t = np.empty(n)
    for k in range(n):
        t0 = time.perf_counter()
        a = policy.act(obs_box[0])
        t1 = time.perf_counter()
        o, _, term, trunc, _ = env.step(a)
        t2 = time.perf_counter()
        ctrl_t[k], step_t[k] = t1 - t0, t2 - t0
        obs_box[0] = o
        if term or trunc:
            obs_box[0] = env.reset(seed=0)[0]
            policy.reset()
    raw_mean = float(raw_t.mean())
    res = {
        "mj_step_us": 1e6 * raw_mean,
        "env_step_zero_action_us": 1e6 * float(env_t.mean()),
        "controller_mean_us": 1e6 * float(ctrl_t.mean()),
        "controller_p99_us": 1e6 * float(np.percentile(ctrl_t, 99)),
        "controller_plus_env_us": 1e6 * float(step_t.mean()),
    }
    res["ratio_env_step_to_mj_step"] = res["env_step_zero_action_us"] / res["mj_step_us"]
    res["ratio_controller_to_mj_step"] = res["controller_mean_us"] / res["mj_step_us"]
    res["ratio_controller_plus_env_to_mj_step"] = res["controller_plus_env_us"] / res["mj_step_us"]
    res["steps"] = n
    for k, v in res.items():
        print(f"{k:<40} {v:10.2f}" if isinstance(v, float) and not math.isnan(v) else f"{k:<40} {v}")
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2))
    if args.profile:
        import cProfile
        import pstats

        obs_box[0] = env.reset(seed=0)[0]
        policy.reset()

        def loop() -> None:
            for _ in range(n):
                o, _, term, trunc, _ = env.step(policy.act(obs_box[0]))
                obs_box[0] = env.reset(seed=0)[0] if term or trunc else o

        prof = cProfile.Profile()
        prof.runcall(loop)
        pstats.Stats(prof).sort_stats("tottime").print_stats(args.profile)
    return 0


def add_parsers(sub: Any) -> None:
    """Register evaluate, compare and bench on an argparse subparsers object."""
    p = sub.add_parser("evaluate", help="run the cascade baseline on a scenario, print and save metrics")
    p.add_argument("--scenario", default=DEFAULT_SCENARIO)
    p.add_argument("--policy", default="cascade", choices=["cascade", "residual"],
                   help="cascade (default), or residual: a trained agent (--model) against the cascade")
    p.add_argument("--model", default=None,
                   help="residual: the agent's model.zip (from coop-envs train); its run's config.yaml sets the env")
    p.add_argument("--mismatch", nargs="+", default=["randomized"],
                   help="residual: mismatch config name(s) (configs/mismatch/); held-out episodes")
    p.add_argument("--controller", default=None, help="controller config name or YAML (default: the scenario's)")
    p.add_argument("--episodes", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="out/evaluate")
    p.set_defaults(func=cmd_evaluate)
    p = sub.add_parser("compare", help="overlay controller configs on one scenario")
    p.add_argument("--scenario", default=DEFAULT_SCENARIO)
    p.add_argument("--configs", nargs="+", required=True)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="out/compare")
    p.set_defaults(func=cmd_compare)
    p = sub.add_parser("bench", help="time mj_step, env.step and the controller on this machine")
    p.add_argument("--steps", type=int, default=3000)
    p.add_argument("--json", default=None)
    p.add_argument("--profile", type=int, default=0, metavar="K",
                   help="also profile controller + env (cProfile) and print the K most expensive functions")
    p.set_defaults(func=cmd_bench)
