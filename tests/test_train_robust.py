"""Training that survives interruption (issue 8 §4): a resumed run continues the interrupted one
exactly, SIGINT / SIGTERM still save the model, run.json and a checkpoint, writes are atomic."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from coop_envs.agents.residual_env import ResidualEnvConfig
from coop_envs.agents.train import TrainConfig, model_class, train
from stable_baselines3 import SAC as SAC_CLASS

from coop_envs.config import to_dict

# One PPO update per episode: wall_all_loops lasts 1.5 s = 75 decisions at 50 Hz; the nominal plant
# with no random initial offset makes every episode start alike, so a resumed run sees what the
# uninterrupted one saw after its first update. Joint-torque residuals of this size never end an
# episode early (set-point ones at log_std -1 can, which would split a rollout across episodes).
PPO = TrainConfig(
    name="resume_ppo",
    algorithm="PPO",
    env=ResidualEnvConfig(mismatch="nominal", initial_offset_std=(0.0, 0.0), residual="joint_torque"),
    total_timesteps=150,
    n_envs=1,
    net_arch=(16, 16),
    n_steps=75,
    batch_size=25,
    n_epochs=2,
    log_std_init=-1.0,
    checkpoint_every=75,
    progress_bar=False,
)
SAC = TrainConfig(
    name="resume_sac",
    algorithm="SAC",
    env=ResidualEnvConfig(mismatch="nominal"),
    total_timesteps=120,
    n_envs=1,
    net_arch=(16, 16),
    batch_size=16,
    learning_starts=20,
    critic_warmup=60,
    checkpoint_every=60,
    gradient_steps=1,
    save_replay_buffer=True,
    progress_bar=False,
)


def _parameters(path: Path, config: TrainConfig) -> dict[str, torch.Tensor]:
    return model_class(config).load(path, device="cpu").policy.state_dict()


def test_resumed_ppo_matches_the_uninterrupted_run(tmp_path: Path) -> None:
    """PPO resumed from the checkpoint after its first update ends with the same class, learning rate and
    parameters (to 1e-6) as the uninterrupted run with the same seed, and the second update moved them."""
    whole, resumed = tmp_path / "whole", tmp_path / "resumed"
    train(PPO, whole)
    checkpoint = whole / "checkpoints" / "model_75_steps.zip"
    assert checkpoint.exists() and checkpoint.with_suffix(".rng.pkl").exists()
    train(PPO, resumed, resume=checkpoint)
    a, b = (model_class(PPO).load(r / "model.zip", device="cpu") for r in (whole, resumed))
    assert type(a) is type(b) and a.num_timesteps == b.num_timesteps == 150
    assert a.policy.optimizer.param_groups[0]["lr"] == b.policy.optimizer.param_groups[0]["lr"] == PPO.learning_rate
    start = _parameters(checkpoint, PPO)
    moved = max(float((a.policy.state_dict()[k] - start[k]).abs().max()) for k in start)
    assert moved > 1e-4
    for key, value in a.policy.state_dict().items():
        np.testing.assert_allclose(b.policy.state_dict()[key].numpy(), value.numpy(), atol=1e-6, err_msg=key)


def test_resumed_sac_keeps_the_warmup_class_and_learning_rates(tmp_path: Path) -> None:
    """A resumed SAC run is the project's warm-up subclass and its actor / entropy learning rates follow the
    same schedule as the uninterrupted run (0 during the critic warm-up, actor_lr_factor x lr after);
    only the latest replay buffer is kept."""
    whole, resumed = tmp_path / "whole", tmp_path / "resumed"
    train(SAC, whole)
    checkpoint = whole / "checkpoints" / "model_60_steps.zip"
    buffers = sorted(p.name for p in (whole / "checkpoints").glob("replay_buffer_*.pkl"))
    assert buffers == ["replay_buffer_120_steps.pkl"]
    # The 60-step checkpoint's buffer was replaced by the later one: the resumed run starts without it.
    train(SAC, resumed, resume=checkpoint)
    a, b = (model_class(SAC).load(r / "model.zip", device="cpu") for r in (whole, resumed))
    assert type(a).__mro__[1] is type(b).__mro__[1] is SAC_CLASS and type(b) is not SAC_CLASS
    assert a._n_updates == b._n_updates > SAC.critic_warmup
    # The optimisers hold the rates the last gradient step used.
    for name in ("actor", "critic"):
        rates = [getattr(m, name).optimizer.param_groups[0]["lr"] for m in (a, b)]
        factor = SAC.actor_lr_factor if name == "actor" else 1.0
        assert rates == pytest.approx([SAC.learning_rate * factor] * 2)
    rates = [m.ent_coef_optimizer.param_groups[0]["lr"] for m in (a, b)]
    assert rates == pytest.approx([SAC.learning_rate * SAC.actor_lr_factor] * 2)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_saves_model_run_json_and_checkpoint(sig: signal.Signals, tmp_path: Path) -> None:
    """SIGINT / SIGTERM during `coop-envs train` stop it with status 0 after writing model.zip, run.json
    (interrupted: the signal's name) and a checkpoint that loads, with no temporary file left behind."""
    config = tmp_path / "long.yaml"
    config.write_text(yaml.safe_dump(to_dict(dataclasses.replace(PPO, name="long", total_timesteps=1_000_000))))
    out = tmp_path / "run"
    argv = [sys.executable, "-m", "coop_envs.cli", "train", "--config", str(config), "--out", str(out)]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 240
    while not (out / "checkpoints").exists() and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.2)  # the first checkpoint: training is under way
    assert proc.poll() is None, proc.communicate()
    os.kill(proc.pid, sig)
    stdout, stderr = proc.communicate(timeout=240)
    assert proc.returncode == 0, stderr[-3000:]
    run = json.loads((out / "run.json").read_text())
    assert run["interrupted"] == sig.name and 0 < run["env_decisions"] < 1_000_000
    last = Path(run["last_checkpoint"])
    assert last.exists() and model_class(PPO).load(last, device="cpu").num_timesteps == run["env_decisions"]
    assert model_class(PPO).load(out / "model.zip", device="cpu").num_timesteps == run["env_decisions"]
    assert not list(out.rglob("*.tmp*")), list(out.rglob("*.tmp*"))
    assert f"stopped by {sig.name}" in stdout
