"""Tests of ``coop-envs sweep`` (agents/sweep.py): strict sweep configs, no Ray in the core, the
smoke sweep on embedded Ray, retries of a killed trial, and interrupt + --resume. The two Ray sweeps
(minutes each) are marked ``sweep`` and deselected by default: ``python -m pytest -q -m sweep``."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from coop_envs.agents.sweep import (
    SWEEP_DIR,
    SweepConfig,
    _resume_point,
    aggregate,
    configuration_key,
    load_sweep_config,
    trial_metrics,
    validate,
)

from coop_envs.config import from_dict
from coop_envs.errors import CoopEnvsError

SMOKE = yaml.safe_load((SWEEP_DIR / "smoke.yaml").read_text())


def _sweep(**changes: object) -> SweepConfig:
    return from_dict(SweepConfig, {**SMOKE, **changes}, "test")


def test_smoke_config_loads_and_expands_to_four_valid_trials() -> None:
    """configs/sweep/smoke.yaml: 2 seeds x 2 training mismatches, every trial a valid TrainConfig."""
    config = load_sweep_config("smoke")
    base = validate(config)
    assert config.grid == {"seed": (0, 1), "env.mismatch": ("nominal", "soft_wall")}
    assert base.torch_threads == config.resources.torch_threads and not base.progress_bar
    assert base.n_envs == 1 and base.net_arch == (16, 16)  # the overrides reached the TrainConfig


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"gird": {"seed": [0]}}, "unknown key 'gird'"),
        ({"grid": {"env.mismatchh": ["nominal"]}}, "unknown key 'mismatchh'"),
        ({"grid": {"learning_rate": [-1.0]}}, "learning_rate: expected a positive number"),
        ({"grid": {"env.mismatch": ["nope"]}}, "unknown mismatch config 'nope'"),
        ({"grid": {"seed": [0], "env.mismatch": ["stiff_wall"]}}, "also a training mismatch"),
        ({"grid": {"torch_threads": [2]}}, "set by the sweep"),
        ({"search": "optuna"}, "expected a space and no grid"),
        ({"space": {"learning_rate": {"uniform": [1e-4, 1e-3]}}}, "takes no space"),
        ({"search": "random", "space": {"gamma": {"uniform": [0.9, 0.8]}}}, "low < high"),
        ({"search": "random", "space": {"gamma": {"uniform": [0.9, 0.99], "choice": [0.9]}}}, "exactly one"),
        ({"search": "random", "space": {"gamma": {"uniform": [0.5, 1.5]}}}, "gamma: expected a number in (0, 1]"),
        ({"evaluation": {"mismatches": [], "episodes": 1}}, "at least one mismatch"),
    ],
)
def test_bad_sweep_configs_are_rejected_naming_the_field(changes: dict[str, object], message: str) -> None:
    """Unknown keys, unknown TrainConfig paths, invalid values (also at a search-space bound),
    unknown or trained-on evaluation mismatches and inconsistent search settings are rejected."""
    with pytest.raises(CoopEnvsError) as info:
        validate(_sweep(**changes))
    assert message in str(info.value)


def test_resume_point_is_the_latest_checkpoint(tmp_path: Path) -> None:
    """A Tune checkpoint directory resumes from its highest model_N_steps.zip (numeric, not lexical)."""
    assert _resume_point(tmp_path) is None
    for n in (900, 10000, 64):
        (tmp_path / f"model_{n}_steps.zip").write_bytes(b"")
    (tmp_path / "model_replay_buffer_20000_steps.pkl").write_bytes(b"")
    assert _resume_point(tmp_path) == tmp_path / "model_10000_steps.zip"


def test_trial_metrics_follow_the_evaluation_means() -> None:
    """A trial's improvement is 1 - agent/cascade of the evaluation's mean RMS errors; score averages."""
    def doc(name: str, f: tuple[float, float], w: tuple[float, float]) -> dict[str, object]:
        summary = {
            "contact_force_error_rms": {"agent": {"mean": f[0]}, "cascade": {"mean": f[1]}},
            "internal_wrench_error_rms": {"agent": {"mean": w[0]}, "cascade": {"mean": w[1]}},
        }
        return {"mismatch": name, "summary": summary}

    m = trial_metrics([doc("a", (1.0, 2.0), (3.0, 2.0)), doc("b", (1.0, 4.0), (1.0, 1.0))])
    assert m["a/contact_force_improvement"] == 0.5 and m["a/internal_wrench_improvement"] == -0.5
    assert m["b/contact_force_improvement"] == 0.75 and m["b/internal_wrench_improvement"] == 0.0
    assert m["score"] == pytest.approx((0.0 + 0.375) / 2)


def test_aggregate_groups_seeds_and_ranks_configurations() -> None:
    """Trials that differ only in the seed form one configuration; its mean and bootstrap CI are over
    the seeds (the CI brackets the mean); the best configuration comes first; unfinished are left out."""
    config = _sweep(grid={"seed": [0, 1, 2], "learning_rate": [1e-4, 1e-3]})
    rng = np.random.default_rng(0)
    trials = []
    for lr, offset in ((1e-4, 0.0), (1e-3, 0.3)):
        for seed in (0, 1, 2):
            f, w = offset + 0.1 * rng.standard_normal(2)
            metrics = {"x/contact_force_improvement": f, "x/internal_wrench_improvement": w, "score": (f + w) / 2}
            trials.append({"status": "finished", "params": {"seed": seed, "learning_rate": lr},
                           "config": {"seed": seed}, "metrics": metrics})
    trials.append({"status": "errored", "params": {"seed": 3, "learning_rate": 1e-4}, "config": {}, "metrics": {}})
    rows = aggregate(trials, config)
    assert [r["configuration"] for r in rows] == [configuration_key({"learning_rate": 1e-3}),
                                                  configuration_key({"learning_rate": 1e-4})]
    for r, lr in zip(rows, (1e-3, 1e-4), strict=True):
        values = [t["metrics"]["x/contact_force_improvement"] for t in trials[:6] if t["params"]["learning_rate"] == lr]
        cell = r["per_mismatch"]["x"]["contact_force"]
        assert r["seeds"] == [0, 1, 2] and cell["n"] == 3
        assert cell["mean"] == pytest.approx(np.mean(values))
        eps = 1e-12  # a resample of one value three times has that mean to rounding
        assert min(values) - eps <= cell["ci95"][0] <= cell["mean"] <= cell["ci95"][1] <= max(values) + eps


def test_variants_apply_their_overrides_and_form_configurations() -> None:
    """configs/sweep/residual_mfid_ablations.yaml: each variant's trial config differs from the full design
    in exactly the ablated fields, and a variant is its own configuration of the table."""
    from coop_envs.agents.sweep import _param_space, trial_train_config

    config = load_sweep_config("residual_mfid_ablations")
    base = validate(config)
    full = trial_train_config(config, base, {"variant": "full", "seed": 0})
    assert full.env.residual == "setpoint" and full.env.history == 8 and full.env.gating
    jt = trial_train_config(config, base, {"variant": "joint_torque", "seed": 0})
    assert jt.env.residual == "joint_torque" and jt.env.action_penalty == 708.0
    assert trial_train_config(config, base, {"variant": "no_history", "seed": 0}).env.history == 0
    assert not trial_train_config(config, base, {"variant": "no_gating", "seed": 0}).env.gating
    raw = trial_train_config(config, base, {"variant": "raw_reward", "seed": 0})
    assert raw.env.reward_baseline == "none" and not raw.env.counterfactual
    assert dataclasses.replace(jt, env=full.env) == full  # nothing else changed
    assert _param_space(config)["variant"] == {"grid_search": list(config.variants)}
    assert configuration_key({"variant": "joint_torque", "seed": 1}) != configuration_key({"variant": "full"})
    with pytest.raises(CoopEnvsError, match="unknown key 'residul'"):
        validate(_sweep(variants={"bad": {"env.residul": "joint_torque"}}))
    with pytest.raises(CoopEnvsError, match="expected under variants"):
        validate(_sweep(grid={"variant": ["x"]}))


def test_reward_ablation_changes_only_the_reward_baseline() -> None:
    """configs/sweep/residual_reward_ablation.yaml: the no_twin trial is residual_designs_3seeds's
    weighted_sum trial with env.reward_baseline none and the longer time limit, nothing else; the
    do-no-harm validation (mismatch, episodes, tolerance) is the same."""
    from coop_envs.agents.sweep import trial_train_config

    ablation = load_sweep_config("residual_reward_ablation")
    designs = load_sweep_config("residual_designs_3seeds")
    assert ablation.train == designs.train and ablation.resources == designs.resources
    assert ablation.grid == designs.grid and ablation.evaluation == designs.evaluation
    no_twin = trial_train_config(ablation, validate(ablation), {"variant": "no_twin", "seed": 1})
    twin = trial_train_config(designs, validate(designs), {"variant": "weighted_sum", "seed": 1})
    assert twin.env.counterfactual and not no_twin.env.counterfactual
    assert no_twin.total_timesteps == twin.total_timesteps == 24576 and no_twin.time_limit_s > twin.time_limit_s
    assert dataclasses.replace(no_twin, env=twin.env, time_limit_s=twin.time_limit_s) == twin


def test_v2_fast_sweep_is_the_reward_ablation_with_the_fast_layout() -> None:
    """configs/sweep/residual_v2_fast_3seeds.yaml: its trial is residual_reward_ablation's no_twin trial
    with residual_mfid_ppo_v2_fast's throughput layout (8 native workers x 128 steps: the same 1024
    decisions per PPO update, validation in another process) and nothing else; one trial at a time."""
    from coop_envs.agents.sweep import trial_train_config

    fast = load_sweep_config("residual_v2_fast_3seeds")
    ablation = load_sweep_config("residual_reward_ablation")
    assert fast.overrides == ablation.overrides and fast.grid == ablation.grid
    assert fast.evaluation == ablation.evaluation and fast.resources.max_concurrent_trials == 1
    trial = trial_train_config(fast, validate(fast), {"seed": 2})
    no_twin = trial_train_config(ablation, validate(ablation), {"variant": "no_twin", "seed": 2})
    assert trial.n_envs * trial.n_steps == no_twin.n_envs * no_twin.n_steps == 1024
    assert trial.vec_env == "native" and trial.eval_process is True and no_twin.eval_process == "auto"
    assert trial.total_timesteps == 24576 and trial.env == no_twin.env
    layout = {"n_envs": trial.n_envs, "n_steps": trial.n_steps, "vec_env": trial.vec_env, "eval_process": True}
    assert dataclasses.replace(no_twin, name=trial.name, description=trial.description, **layout) == trial


def test_optuna_search_suggests_valid_trials_in_the_space() -> None:
    """Tune's OptunaSearch over the sweep's space suggests parameters inside the bounds/choices, and
    each suggestion is a valid trial TrainConfig."""
    from coop_envs.agents.sweep import _param_space, trial_train_config
    from ray.tune.search.optuna import OptunaSearch

    space = {"learning_rate": {"loguniform": [1e-4, 1e-3]}, "seed": {"choice": [0, 1, 2]},
             "env.decision_hz": {"uniform": [25.0, 50.0]}, "n_epochs": {"randint": [1, 4]}}
    config = _sweep(grid={}, search="optuna", space=space, num_samples=4)
    base = validate(config)
    searcher = OptunaSearch(seed=0)
    assert searcher.set_search_properties(config.metric, config.mode, _param_space(config))
    for k in range(8):
        params = searcher.suggest(f"t{k}")
        assert 1e-4 <= params["learning_rate"] <= 1e-3 and params["seed"] in (0, 1, 2)
        assert 25.0 <= params["env.decision_hz"] <= 50.0 and params["n_epochs"] in (1, 2, 3)
        trial = trial_train_config(config, base, params)
        assert trial.env.decision_hz == params["env.decision_hz"] and trial.n_epochs == params["n_epochs"]
        searcher.on_trial_complete(f"t{k}", {config.metric: float(k), "training_iteration": 1})


def test_core_package_and_gym_make_never_import_ray() -> None:
    """Importing coop_envs, both gym.make calls, the CLI parser and even agents.sweep leave Ray unimported."""
    code = (
        "import sys, gymnasium as gym, coop_envs\n"
        "gym.make('CoopImpedance-v1'); gym.make('CoopImpedanceResidual-v1')\n"
        "from coop_envs.cli import build_parser; build_parser()\n"
        "import coop_envs.agents.sweep\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('ray', 'optuna'))\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=300)


# ----------------------------------------------------------------------------------------------
# Embedded Ray (each sweep runs in a subprocess: its own Ray instance, shut down at exit)


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env.pop("RAY_ADDRESS", None)
    env["RAY_USAGE_STATS_ENABLED"] = "0"
    return env


def _sweep_cmd(config: Path | str, out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "coop_envs.cli", "sweep", "--config", str(config), "--out", str(out), *extra]


def _check_finished(doc: dict[str, object], n: int) -> None:
    trials = doc["trials"]
    assert len(trials) == n
    for t in trials:
        assert t["status"] == "finished" and t["finite"], t
        assert t["metrics"] and all(math.isfinite(v) for v in t["metrics"].values())
        assert Path(t["checkpoint"], "model.zip").exists() and Path(t["model"]).exists()
        assert t["decisions"] > 0 and t["wall_time_s"] > 0


@pytest.mark.sweep
def test_smoke_sweep_runs_four_trials_on_embedded_ray(tmp_path: Path) -> None:
    """`coop-envs sweep --config smoke` on embedded Ray: 4 finished trials with finite metrics, a
    checkpoint and a model each, learning curves, and sweep.md aggregating 2 configurations x 2 seeds."""
    out = tmp_path / "smoke"
    run = subprocess.run(_sweep_cmd("smoke", out), env=_env(), capture_output=True, text=True, timeout=900)
    assert run.returncode == 0, run.stderr[-3000:]
    doc = json.loads((out / "sweep.json").read_text())
    _check_finished(doc, 4)
    assert {tuple(sorted(t["params"].items())) for t in doc["trials"]} == {
        (("env.mismatch", m), ("seed", s)) for m in ("nominal", "soft_wall") for s in (0, 1)
    }
    assert all(t["curve"] for t in doc["trials"])
    assert len(doc["aggregate"]) == 2 and all(r["seeds"] == [0, 1] for r in doc["aggregate"])
    md = (out / "sweep.md").read_text()
    assert md.count("| stiff_wall |") == 2 and "Best configuration" in md
    assert len(list((out / "curves").glob("*.png"))) == 2
    assert "Trial status" in run.stdout  # Tune's progress reporter


def _wait_for(predicate: object, what: str, proc: subprocess.Popen[str], timeout: float = 600.0) -> None:
    t0 = time.monotonic()
    while not predicate():  # type: ignore[operator]
        if proc.poll() is not None:
            output = proc.stdout.read() if proc.stdout else ""
            raise AssertionError(f"sweep exited ({proc.returncode}) while waiting for {what}: {output[-3000:]}")
        if time.monotonic() - t0 > timeout:
            proc.kill()
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.5)


def _attempts(trial: Path) -> list[dict[str, object]]:
    log = trial / "attempts.log"
    return [json.loads(line) for line in log.read_text().splitlines()] if log.exists() else []


def _finished_in_tune(trial: Path) -> bool:
    result = trial / "result.json"
    return result.exists() and any(json.loads(line).get("finished") for line in result.read_text().splitlines())


@pytest.mark.sweep
def test_killed_trial_is_retried_and_interrupted_sweep_resumes(tmp_path: Path) -> None:
    """A trial whose worker is SIGKILLed restarts from its Tune checkpoint; SIGINT stops the sweep
    with one trial finished and one not; --resume finishes the other without re-running the first."""
    config = {**SMOKE, "name": "resume", "grid": {"seed": [0], "env.mismatch": ["nominal", "soft_wall"]},
              "resources": {"cpus": 1, "torch_threads": 1, "max_concurrent_trials": 1}}
    path = tmp_path / "resume.yaml"
    path.write_text(yaml.safe_dump(config))
    out = tmp_path / "out"
    experiment = out / "tune"
    proc = subprocess.Popen(_sweep_cmd(path, out), env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)

    def trials() -> list[Path]:
        return sorted(experiment.glob("trial_*")) if experiment.exists() else []

    _wait_for(lambda: any(list(t.glob("checkpoint_*")) and _attempts(t) for t in trials()), "a checkpoint", proc)
    killed = next(t for t in trials() if list(t.glob("checkpoint_*")) and _attempts(t))
    os.kill(int(_attempts(killed)[0]["pid"]), signal.SIGKILL)  # the trial's worker dies mid-training
    _wait_for(lambda: len(trials()) == 2 and sum(map(_finished_in_tune, trials())) == 1, "one finished trial", proc)
    proc.send_signal(signal.SIGINT)
    output, _ = proc.communicate(timeout=300)
    assert proc.returncode == 1, output[-3000:]  # interrupted: not every trial finished
    done = next(t for t in trials() if _finished_in_tune(t))
    done_attempts = _attempts(done)
    partial = json.loads((out / "sweep.json").read_text())
    assert sorted(t["status"] for t in partial["trials"]) == ["finished", "unfinished"]

    run = subprocess.run(_sweep_cmd(path, out, "--resume"), env=_env(), capture_output=True, text=True, timeout=900)
    assert run.returncode == 0, run.stderr[-3000:]
    doc = json.loads((out / "sweep.json").read_text())
    _check_finished(doc, 2)
    assert _attempts(done) == done_attempts  # the finished trial was not run again
    retried = _attempts(killed)
    assert len(retried) >= 2 and retried[1]["resumed_from"], retried  # restarted from its Tune checkpoint
