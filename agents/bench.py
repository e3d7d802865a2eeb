"""``coop-envs bench``: per-physics-step cost of the suite, as ratios to raw ``mj_step`` on the same scene.

Each repeat runs in its own process (``--repeats``, default 3) and times with the thread's CPU clock
(:func:`time.thread_time`), so other processes on a shared machine inflate the figures less than a
wall clock would. Every figure is divided by the raw ``mj_step`` time measured in the same process.
Rows (per physics step, µs, unless stated):

- ``mj_step``: ``mujoco.mj_step`` on the default scene from Python, at the grasp configuration;
- ``env_step``: ``env.step`` with a zero action on ``gym.make("CoopImpedance-v1")``;
- ``act_step``: the cascade's ``policy.act(obs)`` then ``env.step`` through the Gym API;
- ``residual``: ``gym.make("CoopImpedanceResidual-v2")`` with a zero residual, per physics step
  (one decision = ``steps_per_decision`` physics steps), and its decisions per second, resets and the
  counterfactual twin excluded (the raw reward);
- ``controller_p50`` / ``controller_p99``: one ``policy.act`` call, percentiles over the steps of ``act_step``;
- ``residual_with_resets``: what a learner gets from the newest id, ``gym.make("CoopImpedanceResidual-v2")``
  (no counterfactual twin): whole episodes with a zero residual and a fresh seed per episode, ``reset``
  included, per physics step of the learner's env and as decisions/s; ``reset_us`` is one reset,
  ``reset_fraction_of_episode`` the resets' share of the time;
- ``residual_v1_with_resets``: the same on ``CoopImpedanceResidual-v1``, whose counterfactual twin (the
  base controller's episode on the same plant and seed) runs in the episode (keys ``residual_v1_*``,
  ``reset_v1_*``; what ``residual_with_resets`` measured before v2).

Both paths are measured: ``fast`` (the default, compiled) and ``reference`` (``fast=False``, the plain
Python implementation). Resets are timed only in ``residual_with_resets``.

With ``--train-decisions D`` (> 0) each repeat also runs a short ``coop-envs train`` of
``--train-config`` (default the committed agent's, :data:`TRAIN_CONFIG`) for D decisions in its own
process, with its do-no-harm validation in the training process, in another process
(``eval_process``) and without (``eval_every`` 0), and reports the decisions/s and gradient steps/s
of the whole run in the training thread's CPU time (env construction, validation in that thread,
checkpoints and PPO updates included; torch on one thread as the config says).

With ``--vector-envs N`` (> 0) each repeat also times, in its own process, N residual envs
(``CoopImpedanceResidual-v2``, fresh seeds, same-step resets included) driven through SB3's
``VecEnv`` API by a PPO ``MlpPolicy``'s ``predict`` on the batch (torch on one thread), for
``steps // steps_per_decision`` vector steps, the two taking turns: the native vector env (``gym.make_vec``, one
compiled call per decision of all N, :mod:`coop_envs.agents.vector_env`, in
:class:`coop_envs.agents.sb3_vec_env.SB3VecEnv`) and as N single envs in a ``DummyVecEnv`` (what
``coop-envs train`` uses with ``vec_env: dummy``); decisions/s with and without the inference, the
native / DummyVecEnv ratio, and each per physics step as a ratio to raw ``mj_step`` in that process.
"""

from __future__ import annotations

import argparse
import functools
import json
import statistics
import subprocess
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

PATHS = ("fast", "reference")
RESIDUAL_ID = "CoopImpedanceResidual-v2"  # the newest residual id: what a user gets
COUNTERFACTUAL_ID = "CoopImpedanceResidual-v1"  # the counterfactual reward's id (the twin)
TRAIN_CONFIG = "residual_mfid_ppo_fallback"  # the committed agent's training config


def _raw_mj_step(steps: int, arm_model: str | None = None) -> float:
    """Mean thread CPU time (µs) of one ``mj_step`` of the default scene (or ``arm_model``'s) at the grasp
    configuration."""
    import mujoco

    env = gym.make("CoopImpedance-v1", arm_model=arm_model)
    env.reset(seed=0)
    ph = env.unwrapped.physics
    m, d = ph.model, ph.data
    step = mujoco.mj_step
    for _ in range(50):
        step(m, d)
    env.reset(seed=0)
    t0 = time.thread_time()
    for _ in range(steps):
        step(m, d)
    out = 1e6 * (time.thread_time() - t0) / steps
    env.close()
    return out


def _env_zero(fast: bool, steps: int, arm_model: str | None = None) -> float:
    """Mean thread CPU time (µs) of ``env.step(0)`` (resets excluded)."""
    env = gym.make("CoopImpedance-v1", fast=fast, arm_model=arm_model)
    zero = np.zeros(env.action_space.shape, np.float32)
    env.reset(seed=0)
    for _ in range(20):  # warm-up (compilation, checker)
        env.step(zero)
    env.reset(seed=0)
    total, done = 0.0, 0
    while done < steps:
        t0 = time.thread_time()
        _, _, term, trunc, _ = env.step(zero)
        total += time.thread_time() - t0
        done += 1
        if term or trunc:
            env.reset(seed=0)
    env.close()
    return 1e6 * total / steps


def _act_step(fast: bool, steps: int, arm_model: str | None = None) -> tuple[float, float, float]:
    """Mean thread CPU time (µs) of cascade ``act`` + ``env.step``, and the controller's p50 and p99 (µs)."""
    from coop_envs.baselines.cascade import CascadePolicy
    from coop_envs.baselines.config import load_controller_config

    env = gym.make("CoopImpedance-v1", fast=fast, arm_model=arm_model)
    config = load_controller_config(env.unwrapped.scenario.controller).for_scene(env.unwrapped.scene)
    policy = CascadePolicy(config, env.unwrapped.n_arms)
    obs, _ = env.reset(seed=0)
    policy.act(obs)  # warm-up: loads the compiled kernels
    policy.reset()
    ctrl = np.empty(steps)
    total = 0.0
    for k in range(steps):
        t0 = time.thread_time()
        a = policy.act(obs)
        t1 = time.thread_time()
        obs, _, term, trunc, _ = env.step(a)
        t2 = time.thread_time()
        ctrl[k] = t1 - t0
        total += t2 - t0
        if term or trunc:
            obs, _ = env.reset(seed=0)
            policy.reset()
    env.close()
    return 1e6 * total / steps, 1e6 * float(np.percentile(ctrl, 50)), 1e6 * float(np.percentile(ctrl, 99))


def _residual(fast: bool, steps: int, arm_model: str | None = None) -> float:
    """Mean thread CPU time (µs) per physics step of the residual env (default arms, or ``arm_model``'s)
    with a zero residual, its counterfactual twin excluded (the raw reward: the fast path runs the twin
    in an episode's first step, which this row does not time; ``residual_with_resets`` does)."""
    env = gym.make(RESIDUAL_ID, fast=fast, arm_model=arm_model)  # v2: no twin
    per = env.unwrapped.steps_per_decision
    zero = np.zeros(env.action_space.shape, np.float32)
    env.reset(seed=0)
    env.step(zero)  # warm-up
    env.reset(seed=0)
    decisions = max(1, steps // per)
    total, physics_steps = 0.0, 0
    for _ in range(decisions):
        t0 = time.thread_time()
        _, _, term, trunc, _ = env.step(zero)
        total += time.thread_time() - t0
        physics_steps += per
        if term or trunc:
            env.reset(seed=0)
    env.close()
    return 1e6 * total / physics_steps


def _residual_with_resets(fast: bool, steps: int, arm_model: str | None = None, env_id: str = RESIDUAL_ID
                          ) -> tuple[float, float, float]:
    """Whole episodes of ``env_id`` (zero residual, seeds 1, 2, ...) until at least ``steps`` physics
    steps: (mean thread CPU µs per physics step with the resets included, mean µs of one reset, the
    resets' fraction of the total)."""
    with warnings.catch_warnings():  # v1 is timed on purpose: not Gymnasium's "out of date" notice
        warnings.filterwarnings("ignore", message=".*is out of date", category=DeprecationWarning)
        env = gym.make(env_id, fast=fast, arm_model=arm_model)
    per = env.unwrapped.steps_per_decision
    zero = np.zeros(env.action_space.shape, np.float32)
    env.reset(seed=0)
    env.step(zero)  # warm-up
    reset_s, total, physics_steps, resets, seed = 0.0, 0.0, 0, 0, 0
    while physics_steps < steps:
        seed += 1
        t0 = time.thread_time()
        env.reset(seed=seed)
        t1 = time.thread_time()
        reset_s += t1 - t0
        resets += 1
        term = trunc = False
        while not (term or trunc):
            _, _, term, trunc, _ = env.step(zero)
            physics_steps += per
        total += time.thread_time() - t0
    env.close()
    return 1e6 * total / physics_steps, 1e6 * reset_s / resets, reset_s / total


def measure(path: str, steps: int, arm_model: str | None = None) -> dict[str, float]:
    """One repeat of every row for ``path`` ("fast" or "reference"), in this process; ``arm_model`` (panda,
    ur5) times that pair instead of the default scene's."""
    import coop_envs  # noqa: F401  (registers the envs)

    fast = path == "fast"
    raw = _raw_mj_step(steps, arm_model)
    env_us = _env_zero(fast, steps, arm_model)
    act_us, p50, p99 = _act_step(fast, steps, arm_model)
    res_us = _residual(fast, steps, arm_model)
    resets_us, reset_us, reset_fraction = _residual_with_resets(fast, steps, arm_model)
    v1_us, v1_reset_us, v1_reset_fraction = _residual_with_resets(fast, steps, arm_model, COUNTERFACTUAL_ID)
    raw_after = _raw_mj_step(steps, arm_model)
    raw = min(raw, raw_after)  # the same scene before and after: the less disturbed figure
    return {
        "mj_step_us": raw,
        "env_step_us": env_us,
        "act_step_us": act_us,
        "residual_step_us": res_us,
        "controller_p50_us": p50,
        "controller_p99_us": p99,
        "ratio_env_step_to_mj_step": env_us / raw,
        "ratio_controller_plus_env_to_mj_step": act_us / raw,
        "ratio_residual_env_to_mj_step": res_us / raw,
        "residual_decisions_per_s": 1e6 / (res_us * _steps_per_decision()),
        "residual_with_resets_step_us": resets_us,
        "ratio_residual_env_with_resets_to_mj_step": resets_us / raw,
        "residual_with_resets_decisions_per_s": 1e6 / (resets_us * _steps_per_decision()),
        "reset_us": reset_us,
        "reset_fraction_of_episode": reset_fraction,
        "residual_v1_with_resets_step_us": v1_us,
        "ratio_residual_v1_env_with_resets_to_mj_step": v1_us / raw,
        "residual_v1_with_resets_decisions_per_s": 1e6 / (v1_us * _steps_per_decision()),
        "reset_v1_us": v1_reset_us,
        "reset_v1_fraction_of_episode": v1_reset_fraction,
    }


VALIDATION_MODES = {"inline": {"eval_process": False}, "process": {"eval_process": True}, "none": {"eval_every": 0}}


def train_throughput(config_name: str, decisions: int, validation: str, vec_env: str | None = None
                     ) -> dict[str, float]:
    """A short training run of ``config_name`` for ``decisions`` decisions into a temporary directory,
    with its do-no-harm validation in the training process (``validation`` "inline"), in another
    process ("process", ``eval_process``; its CPU is not this thread's) or without ("none",
    ``eval_every`` 0), on the config's vector env or ``vec_env``'s, timed on this thread's CPU clock:
    decisions/s and gradient steps/s of the whole run (see the module docstring)."""
    import dataclasses
    import tempfile

    import stable_baselines3  # noqa: F401  (imported before the clock starts, as torch)
    import torch  # noqa: F401
    from coop_envs.agents.train import load_train_config, train

    config = dataclasses.replace(load_train_config(config_name), total_timesteps=decisions, time_limit_s=None,
                                 progress_bar=False, **VALIDATION_MODES[validation])
    if vec_env is not None:
        config = dataclasses.replace(config, vec_env=vec_env)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.thread_time()
        train(config, Path(tmp))
        cpu = time.thread_time() - t0
        run = json.loads((Path(tmp) / "run.json").read_text())
    return {"train_decisions_per_s": run["env_decisions"] / cpu,
            "train_gradient_steps_per_s": run["gradient_steps"] / cpu,
            "train_cpu_s": cpu, "train_decisions": run["env_decisions"]}


def _drive(venv: Any, model: Any, obs: Any, steps: int) -> tuple[Any, float, float]:
    """``steps`` vector steps of ``venv`` (an SB3 VecEnv) from observations ``obs`` with ``model.predict`` on
    each batch: (the last observations, thread CPU seconds in total and in the env's step)."""
    total = in_env = 0.0
    for _ in range(steps):
        t0 = time.thread_time()
        actions, _ = model.predict(obs, deterministic=True)
        t1 = time.thread_time()
        venv.step_async(actions)
        obs = venv.step_wait()[0]
        t2 = time.thread_time()
        total += t2 - t0
        in_env += t2 - t1
    return obs, total, in_env


VECTOR_ROUNDS = 6  # the two vector envs take turns, so that a change of the machine's load hits both alike


def vector_throughput(n: int, steps: int) -> dict[str, float]:
    """The native vector env against ``n`` single envs in a DummyVecEnv, ``steps`` vector steps each (in
    :data:`VECTOR_ROUNDS` turns, alternating which goes first; seeds from 95000, training-mix seeds), with a
    PPO MlpPolicy's inference (module docstring): decisions/s, ratios, per physics step to mj_step."""
    import stable_baselines3  # noqa: F401  (imported before the clock starts)
    import torch
    from coop_envs.agents.residual_env import CoopImpedanceResidualEnv
    from coop_envs.agents.sb3_vec_env import SB3VecEnv
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    torch.set_num_threads(1)
    raw = _raw_mj_step(2000)
    envs = {"native": SB3VecEnv(gym.make_vec(RESIDUAL_ID, num_envs=n)),
            "dummy": DummyVecEnv([functools.partial(CoopImpedanceResidualEnv, default_reward_baseline="none")
                                  for _ in range(n)])}  # v2's env, without gym.make's wrappers
    model = PPO("MlpPolicy", envs["native"], device="cpu", seed=0)
    obs, times = {}, {name: [0.0, 0.0] for name in envs}
    for name, venv in envs.items():
        venv.seed(95000)
        obs[name] = _drive(venv, model, venv.reset(), 2)[0]  # warm-up: loads the compiled code
    per_round = max(1, steps // VECTOR_ROUNDS)
    for k in range(VECTOR_ROUNDS):
        for name in (("native", "dummy") if k % 2 == 0 else ("dummy", "native")):
            obs[name], total, in_env = _drive(envs[name], model, obs[name], per_round)
            times[name][0] += total
            times[name][1] += in_env
    per = _steps_per_decision()
    decisions = per_round * VECTOR_ROUNDS * n
    out: dict[str, float] = {"vector_envs": n}
    for name, (total, in_env) in times.items():
        out[f"{name}_decisions_per_s"] = decisions / total
        out[f"{name}_env_decisions_per_s"] = decisions / in_env
        out[f"ratio_{name}_with_inference_to_mj_step"] = 1e6 * total / (decisions * per) / raw
        out[f"ratio_{name}_env_to_mj_step"] = 1e6 * in_env / (decisions * per) / raw
        envs[name].close()
    out["mj_step_us"] = min(raw, _raw_mj_step(2000))
    out["ratio_native_to_dummy_decisions"] = out["native_decisions_per_s"] / out["dummy_decisions_per_s"]
    out["ratio_native_to_dummy_env_decisions"] = out["native_env_decisions_per_s"] / out["dummy_env_decisions_per_s"]
    return out


def _steps_per_decision() -> int:
    from coop_envs.agents.residual_env import ResidualEnvConfig

    cfg = ResidualEnvConfig()
    return round(1.0 / (cfg.decision_hz * 1e-3))


def _worker(call: str) -> dict[str, float]:
    """Run ``coop_envs.agents.bench.CALL`` in a new process; its printed JSON dict."""
    cmd = [sys.executable, "-c", f"import json; from coop_envs.agents import bench; print(json.dumps(bench.{call}))"]
    res = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if res.returncode != 0:
        raise RuntimeError(f"bench worker ({call}) failed:\n{res.stderr[-2000:]}")
    out: dict[str, float] = json.loads(res.stdout.strip().splitlines()[-1])
    return out


TRAIN_ROWS = {"train_with_validation": "inline", "train_with_validation_process": "process",
              "train_without_validation": "none"}
VECTOR_ROW = "vector"  # vector_throughput's results
_VECTOR_LABELS = {
    "native_decisions_per_s": "native vector env + PPO predict, decisions/s",
    "dummy_decisions_per_s": "DummyVecEnv of single envs + PPO predict, decisions/s",
    "ratio_native_to_dummy_decisions": "native / DummyVecEnv, with predict",
    "native_env_decisions_per_s": "native vector env alone (step), decisions/s",
    "dummy_env_decisions_per_s": "DummyVecEnv alone (step), decisions/s",
    "ratio_native_to_dummy_env_decisions": "native / DummyVecEnv, env step alone",
    "ratio_native_with_inference_to_mj_step": "native + predict, per physics step × mj_step",
    "ratio_dummy_with_inference_to_mj_step": "DummyVecEnv + predict, per physics step × mj_step",
}


def run(
    paths: tuple[str, ...], steps: int, repeats: int, arm_model: str | None = None, train_decisions: int = 0,
    train_config: str = TRAIN_CONFIG, vector_envs: int = 0,
) -> dict[str, list[dict[str, float]]]:
    """``repeats`` separate processes per path; each returns :func:`measure`'s dict; with
    ``train_decisions`` > 0 also per repeat the two :func:`train_throughput` runs, with ``vector_envs``
    > 0 :func:`vector_throughput` (own processes)."""
    out: dict[str, list[dict[str, float]]] = {p: [] for p in paths}
    if train_decisions > 0:
        out |= {r: [] for r in TRAIN_ROWS}
    if vector_envs > 0:
        out[VECTOR_ROW] = []
    for _ in range(repeats):
        for p in paths:
            out[p].append(_worker(f"measure({p!r}, {steps}, {arm_model!r})"))
        if vector_envs > 0:
            vector_steps = max(1, steps // _steps_per_decision())
            out[VECTOR_ROW].append(_worker(f"vector_throughput({vector_envs}, {vector_steps})"))
        if train_decisions > 0:
            for row in TRAIN_ROWS:
                out[row].append(_worker(f"train_throughput({train_config!r}, {train_decisions}, "
                                        f"{TRAIN_ROWS[row]!r})"))
    return out


_LABELS = {
    "mj_step_us": ("raw mj_step", None),
    "env_step_us": ("env.step, zero action (gym.make)", "ratio_env_step_to_mj_step"),
    "act_step_us": ("cascade act + env.step (Gym API)", "ratio_controller_plus_env_to_mj_step"),
    "residual_step_us": ("residual env, per physics step (no resets, no twin)", "ratio_residual_env_to_mj_step"),
    "controller_p50_us": ("controller p50", None),
    "controller_p99_us": ("controller p99", None),
    "residual_with_resets_step_us": ("residual env (v2) with resets, per physics step",
                                     "ratio_residual_env_with_resets_to_mj_step"),
    "reset_us": ("residual env (v2) reset (one)", None),
    "residual_v1_with_resets_step_us": ("residual env v1 (counterfactual twin) with resets, per physics step",
                                        "ratio_residual_v1_env_with_resets_to_mj_step"),
    "reset_v1_us": ("residual env v1 reset (one)", None),
}


def table(results: dict[str, list[dict[str, float]]]) -> str:
    """Markdown table: per path and row, min / median over the repeats, µs and × raw mj_step."""
    lines = ["| path | per physics step | µs min | µs median | × mj_step min | × mj_step median |",
             "|---|---|---|---|---|---|"]
    for path, reps in results.items():
        if path in TRAIN_ROWS or path == VECTOR_ROW:
            continue
        for key, (label, ratio) in _LABELS.items():
            vals = [r[key] for r in reps]
            rs = [r[ratio] for r in reps] if ratio else [r[key] / r["mj_step_us"] for r in reps]
            lines.append(f"| {path} | {label} | {min(vals):.1f} | {statistics.median(vals):.1f} | "
                         f"{min(rs):.2f} | {statistics.median(rs):.2f} |")
        dps = [r["residual_decisions_per_s"] for r in reps]
        lines.append(f"| {path} | residual env decisions/s | {min(dps):.0f} | {statistics.median(dps):.0f} | | |")
        for key, label in (("residual_with_resets_decisions_per_s", "residual env (v2) decisions/s, resets included"),
                           ("reset_fraction_of_episode", "v2 resets' share of the episode time"),
                           ("residual_v1_with_resets_decisions_per_s", "residual env v1 decisions/s, resets included"),
                           ("reset_v1_fraction_of_episode", "v1 resets' share of the episode time")):
            vals = [r[key] for r in reps]
            lines.append(f"| {path} | {label} | {min(vals):.3g} | {statistics.median(vals):.3g} | | |")
    for row in TRAIN_ROWS:
        if row not in results:
            continue
        for key in ("train_decisions_per_s", "train_gradient_steps_per_s"):
            vals = [r[key] for r in results[row]]
            lines.append(f"| {row} | {key.removeprefix('train_')} (min, median) | {min(vals):.1f} | "
                         f"{statistics.median(vals):.1f} | | |")
    for key, label in _VECTOR_LABELS.items() if VECTOR_ROW in results else ():
        vals = [r[key] for r in results[VECTOR_ROW]]
        n = int(results[VECTOR_ROW][0]["vector_envs"])
        lines.append(f"| vector, N = {n} | {label} (min, median) | {min(vals):.3g} | "
                     f"{statistics.median(vals):.3g} | | |")
    return "\n".join(lines)


def flat(results: dict[str, list[dict[str, float]]]) -> dict[str, Any]:
    """Flat JSON: the default path's medians under the plain keys, every path's under ``PATH_KEY``."""
    out: dict[str, Any] = {}
    default = "fast" if "fast" in results else next(iter(results))
    out["repeats"] = len(results[default])
    for path, reps in results.items():
        for key in reps[0]:
            vals = [r[key] for r in reps]
            out[f"{path}_{key}_median"] = statistics.median(vals)
            out[f"{path}_{key}_min"] = min(vals)
            if path == default:
                out[key] = statistics.median(vals)
    out["default_path"] = default
    return out


def cmd_bench(args: argparse.Namespace) -> int:
    """Run the benchmark, print the table and write the flat JSON."""
    paths = PATHS if args.path == "both" else (args.path,)
    results = run(paths, args.steps, args.repeats, args.arm_model, args.train_decisions, args.train_config,
                  args.vector_envs)
    print(table(results))
    doc = flat(results)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(doc | {"steps": args.steps, "raw": results}, indent=2))
        print(f"wrote {args.json}")
    return 0
