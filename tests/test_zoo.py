"""The clients people already use for training: rl-zoo3 with the shipped hyper-parameters
(coop_envs.agents.zoo), and SB3's progress bar over a resumed run."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from coop_envs.agents.train import load_train_config

ZOO_STEPS = 1024  # one PPO rollout (2 workers x 512 steps) and its update
ENV_ID = "CoopImpedanceResidual-v1"


def test_zoo_hyperparams_are_the_shipped_agents_ppo_settings() -> None:
    """Both env ids have an entry; each is the training config's PPO settings, the residual env's with the
    run's env config on its first scenario."""
    from coop_envs.agents.zoo import SOURCE, hyperparams

    config = load_train_config(SOURCE)
    assert set(hyperparams) == {"CoopImpedance-v1", ENV_ID}
    for entry in hyperparams.values():
        assert (entry["n_envs"], entry["n_steps"], entry["batch_size"], entry["n_epochs"]) == (
            config.n_envs, config.n_steps, config.batch_size, config.n_epochs)
        assert (entry["learning_rate"], entry["gamma"]) == (config.learning_rate, config.gamma)
        assert entry["policy_kwargs"]["net_arch"]["pi"] == list(config.net_arch)
        assert entry["policy_kwargs"]["log_std_init"] == config.log_std_init
        assert bool(entry["normalize"]) == config.normalize
    env = hyperparams[ENV_ID]["env_kwargs"]["config"]
    assert env["base"] == config.env.base == "cascade_pi_mfid" and env["scenario"] == config.scenarios[0]
    assert "env_kwargs" not in hyperparams["CoopImpedance-v1"]


@pytest.mark.zoo
def test_zoo_trains_and_replays(tmp_path: Path) -> None:
    """docs/zoo.md's commands, shortened: rl-zoo3 trains PPO on the residual env with
    ``--conf-file coop_envs.agents.zoo`` (one rollout), saves the model and the VecNormalize statistics,
    and ``rl_zoo3.enjoy`` replays a whole episode (75 decisions of 1.5 s at 50 Hz) with them."""
    pytest.importorskip("rl_zoo3")
    common = ["--algo", "ppo", "--env", ENV_ID, "--gym-packages", "coop_envs", "-f", str(tmp_path), "--device", "cpu"]
    train = subprocess.run([sys.executable, "-m", "rl_zoo3.train", *common, "--conf-file", "coop_envs.agents.zoo",
                            "-n", str(ZOO_STEPS), "--seed", "0", "--eval-freq", "-1"],
                           capture_output=True, text=True, timeout=900)
    assert train.returncode == 0, train.stderr[-3000:]
    run = tmp_path / "ppo" / f"{ENV_ID}_1"
    assert (run / f"{ENV_ID}.zip").exists() and (run / ENV_ID / "vecnormalize.pkl").exists()
    saved = dict(yaml.load((run / ENV_ID / "config.yml").read_text(), Loader=yaml.UnsafeLoader))
    assert saved["n_steps"] == 512 and saved["env_kwargs"]["config"]["base"] == "cascade_pi_mfid"
    assert re.search(rf"total_timesteps\s*\|\s*{ZOO_STEPS}\s", train.stdout + train.stderr), train.stdout[-2000:]
    enjoy = subprocess.run([sys.executable, "-m", "rl_zoo3.enjoy", *common, "--exp-id", "1", "-n", "80",
                            "--no-render", "--deterministic"], capture_output=True, text=True, timeout=900)
    assert enjoy.returncode == 0, enjoy.stderr[-3000:]
    assert "Loading running average" in enjoy.stdout and "Episode Length 75" in enjoy.stdout, enjoy.stdout


def test_progress_bar_total_is_the_steps_learn_takes() -> None:
    """A resumed PPO run (2 workers x 64 steps per rollout, 786 steps left) takes 7 whole rollouts, 896
    steps: the bar's total is 896 and it ends full, not at 896/786 (SB3's own total)."""
    pytest.importorskip("stable_baselines3")
    from coop_envs.agents.train import _progress_bar_callback, learn_steps
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    model = PPO("MlpPolicy", make_vec_env("Pendulum-v1", n_envs=2, seed=0), n_steps=64, batch_size=64, n_epochs=1,
                seed=0, device="cpu")
    model.learn(256)
    start = model.num_timesteps
    assert learn_steps(model, 786) == 896 and learn_steps(model, 768) == 768
    bar = _progress_bar_callback()
    model.learn(786, reset_num_timesteps=False, callback=bar)
    assert model.num_timesteps - start == bar.pbar.total == bar.pbar.n == 896
