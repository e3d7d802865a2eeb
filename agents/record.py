"""Offline datasets of the classical controllers in Farama's Minari format (``coop-envs record``).

A dataset holds episodes of one classical controller (``cascade``, ``cascade_pi``, ``cascade_fid``,
``cascade_pi_fid``, ``cascade_mfid``, ``cascade_pi_mfid``: :data:`coop_envs.agents.residual_env.ADAPTIVE_BASES`)
on ``CoopImpedanceResidual-v2`` (the newest id; with ``base: none`` the same env as v1) configured as the
from-scratch env at the physics rate (:func:`recording_config`: ``base: none``, ``residual: joint_torque``,
one decision per 1 ms physics step, no history or identification features). Its action is the whole
normalised joint torque the controller commands, so that the dataset pairs the learner's observation with the classical
controller's action, on any plant of the mismatch suite (a randomised mismatch draws each episode's
plant from the episode's seed). The env's spec (id and keyword arguments) is stored with the dataset:
``dataset.recover_environment()`` rebuilds the env, and resetting it with an episode's seed and
replaying its actions reproduces its observations.

Stored per step: observations, actions, rewards, terminations, truncations and the env's infos
(:func:`storable_info`: every key; ``mujoco_warnings`` joined into one string, ``plant`` as its fields
with NaN for "nominal"). The storage is Minari's HDF5 format: ``pip install "coop-envs[datasets]"``
(Minari with h5py; the episodes are assembled here, so Minari's ``create`` extra (JAX) is not needed).
"""

from __future__ import annotations

import dataclasses
import math
import os
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from coop_envs.agents.residual_env import ADAPTIVE_BASES, with_adaptation
from coop_envs.baselines.cascade import CascadePolicy
from coop_envs.baselines.config import load_controller_config
from tqdm import tqdm

from coop_envs import __version__
from coop_envs.errors import CoopEnvsError
from coop_envs.params import load_scene

RECORD_POLICIES = tuple(ADAPTIVE_BASES)
ENV_ID = "CoopImpedanceResidual-v2"


def recording_config(scenario: str, mismatch: str, arm_model: str, controller: str | None) -> dict[str, Any]:
    """The residual env config of a recording: the from-scratch action (the whole joint torque, base
    none) decided at the physics rate, on ``mismatch``'s plant; plain values only (the env spec is JSON)."""
    return {
        "scenario": scenario,
        "mismatch": mismatch,
        "arm_model": arm_model,
        "controller": controller,
        "base": "none",
        "residual": "joint_torque",
        "reward_baseline": "none",
        "decision_hz": 1.0 / load_scene().timestep,
        "history": 0,
        "features": False,
    }


def storable_info(info: dict[str, Any]) -> dict[str, Any]:
    """``info`` in the types Minari's HDF5 storage keeps: nested dicts, numbers, arrays and strings
    (``mujoco_warnings`` joined by newlines; a dataclass as a dict of its fields; None as NaN)."""
    out: dict[str, Any] = {}
    for key, value in info.items():
        if key == "mujoco_warnings":
            out[key] = "\n".join(value)
        elif dataclasses.is_dataclass(value) and not isinstance(value, type):
            out[key] = storable_info({f.name: getattr(value, f.name) for f in dataclasses.fields(value)})
        elif isinstance(value, dict):
            out[key] = storable_info(value)
        elif value is None:
            out[key] = math.nan
        elif isinstance(value, tuple | list):
            out[key] = np.asarray(value, dtype=float)
        else:
            out[key] = value
    return out


def _stack(infos: list[dict[str, Any]]) -> dict[str, Any]:
    """Per-step info dicts (one structure) as one dict of per-step lists (Minari's episode layout)."""
    first = infos[0]
    return {k: _stack([i[k] for i in infos]) if isinstance(first[k], dict) else [i[k] for i in infos] for k in first}


def controller_policy(env: gym.Env, policy: str) -> tuple[CascadePolicy, Callable[[], np.ndarray]]:
    """The classical controller ``policy`` for the recording env ``env`` (modelling its nominal arms)
    and the function giving the plant observation it acts on (the env's inner observation)."""
    renv = env.unwrapped
    base = load_controller_config(renv.config.controller or renv.scenario.controller)
    cascade = CascadePolicy(with_adaptation(base, policy).for_scene(renv.nominal_scene), renv.n_arms)
    return cascade, lambda: renv._inner_obs


def check_output(out: Path) -> tuple[Any, Any]:
    """Minari and its EpisodeBuffer, once ``out`` is checked: a new directory named as a Minari dataset id
    (``NAME-vVERSION``); raises CoopEnvsError without Minari (the ``datasets`` extra)."""
    try:
        import h5py  # noqa: F401 - Minari's HDF5 storage
        import minari
        from minari.data_collector import EpisodeBuffer
        from minari.dataset.minari_dataset import parse_dataset_id
    except ImportError as exc:
        raise CoopEnvsError(f'recording needs Minari with h5py: pip install "coop-envs[datasets]" ({exc})') from exc
    try:
        parse_dataset_id(out.name)
    except (ValueError, TypeError):
        raise CoopEnvsError(f"--out: expected a directory named NAME-vVERSION (the Minari dataset id, e.g. "
                            f"wall-cascade-v0), got {out.name!r}") from None
    if out.exists():
        raise CoopEnvsError(f"--out: expected a new directory, got the existing {str(out)!r}")
    return minari, EpisodeBuffer


def record(
    policy: str,
    scenario: str,
    mismatch: str,
    episodes: int,
    seed: int,
    out: Path,
    arm_model: str = "philips",
    controller: str | None = None,
    progress: bool = False,
) -> Any:
    """Record ``episodes`` episodes (reset seeds ``seed``, ``seed + 1``, ...) of ``policy`` and write them
    as the Minari dataset ``out`` (a new directory; Minari's id is its name, its root the parent);
    returns the :class:`minari.MinariDataset`."""
    minari, episode_buffer = check_output(out)
    if policy not in RECORD_POLICIES:
        raise CoopEnvsError(f"--policy: expected one of {list(RECORD_POLICIES)}, got {policy!r}")
    env = gym.make(ENV_ID, config=recording_config(scenario, mismatch, arm_model, controller))
    cascade, plant_obs = controller_policy(env, policy)
    buffers = []
    for k in tqdm(range(episodes), desc=f"record {policy}", unit="ep", disable=not progress):
        obs, info = env.reset(seed=seed + k)
        cascade.reset()
        observations, actions, infos = [obs], [], [storable_info(info)]
        rewards: list[float] = []
        terminations: list[bool] = []
        truncations: list[bool] = []
        done = False
        while not done:
            action = np.clip(cascade.act(plant_obs()), -1.0, 1.0).astype(np.float32)
            obs, reward, terminated, truncated, info = env.step(action)
            observations.append(obs)
            actions.append(action)
            rewards.append(reward)
            terminations.append(terminated)
            truncations.append(truncated)
            infos.append(storable_info(info))
            done = terminated or truncated
        buffers.append(episode_buffer(id=k, seed=seed + k, observations=np.stack(observations),
                                     actions=np.stack(actions), rewards=rewards, terminations=terminations,
                                     truncations=truncations, infos=_stack(infos)))
    out.parent.mkdir(parents=True, exist_ok=True)
    previous = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(out.parent.resolve())
    try:
        with warnings.catch_warnings():  # Minari's advice to name an author, an e-mail and a code link
            warnings.filterwarnings("ignore", message=".*is set to None", category=UserWarning)
            return minari.create_dataset_from_buffers(
                out.name, buffers, env=env, algorithm_name=policy, data_format="hdf5",
                description=f"{policy} on {scenario} (mismatch {mismatch}, {arm_model} arms), "
                            f"{episodes} episodes from reset seed {seed}; recorded by coop-envs record",
                requirements=[f"coop-envs=={__version__}"],
            )
    finally:
        env.close()
        if previous is None:
            del os.environ["MINARI_DATASETS_PATH"]
        else:
            os.environ["MINARI_DATASETS_PATH"] = previous
