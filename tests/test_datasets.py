"""Minari datasets of the classical controllers (coop-envs record) and the one info structure they need:
``reset`` and ``step`` return the same info keys in both envs."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import coop_envs
from coop_envs import cli
from coop_envs.cli import main

minari = pytest.importorskip("minari")
pytest.importorskip("h5py")

from coop_envs.agents.record import RECORD_POLICIES  # noqa: E402 - after the skip: needs gymnasium only

SHORT = 0.05  # [s] of the test scenario: 50 physics steps


def _structure(info: dict[str, Any]) -> dict[str, Any]:
    """The info's keys, nested dicts as their own structures, leaves as their types."""
    return {k: _structure(v) if isinstance(v, dict) else type(v) for k, v in info.items()}


def _short_scenario(tmp_path: Path) -> Path:
    """wall_all_loops cut to SHORT seconds (a scenario YAML named as its file stem)."""
    text = (Path(coop_envs.__file__).parent.parent / "configs" / "scenarios" / "wall_all_loops.yaml").read_text()
    path = tmp_path / "short_wall.yaml"
    path.write_text(text.replace("duration: 1.5", f"duration: {SHORT}").replace("name: wall_all_loops",
                                                                                 "name: short_wall"))
    return path


@pytest.mark.parametrize("fast", [True, False], ids=["fast", "reference"])
def test_base_env_reset_and_step_infos_have_one_structure(fast: bool) -> None:
    """CoopImpedance-v1: reset's info has step's keys and value types; the episode is not ending."""
    env = gym.make("CoopImpedance-v1", fast=fast)
    _, reset_info = env.reset(seed=0)
    _, _, _, _, step_info = env.step(np.zeros(env.action_space.shape, np.float32))
    assert _structure(reset_info) == _structure(step_info)
    assert reset_info["termination_reason"] == "" and reset_info["mujoco_warnings"] == ()
    assert reset_info["time"] == 0.0 and reset_info["action_clipped"] == 0 and not reset_info["diverged"]
    env.close()


@pytest.mark.parametrize("record", [False, True], ids=["plain", "record"])
def test_residual_env_reset_and_step_infos_have_one_structure(record: bool) -> None:
    """CoopImpedanceResidual-v1: reset's info has step's keys (reward terms by name, zero at reset), the
    inner env's state at reset, no termination reason, no warnings."""
    env = gym.make("CoopImpedanceResidual-v1", record=record)
    _, reset_info = env.reset(seed=0)
    _, _, _, _, step_info = env.step(np.zeros(env.action_space.shape, np.float32))
    assert reset_info.keys() == step_info.keys()
    if record:
        assert reset_info.pop("trace") == {} and step_info.pop("trace")
    assert _structure(reset_info) == _structure(step_info)
    assert set(reset_info["reward_terms"].values()) == {0.0}
    assert reset_info["termination_reason"] == "" and reset_info["mujoco_warnings"] == ()
    assert reset_info["time"] == 0.0 < step_info["time"] and reset_info["plant"] == step_info["plant"]
    inner_info = env.unwrapped.inner.reset(seed=0)[1]  # the same plant and seed: the same state
    np.testing.assert_array_equal(reset_info["internal_wrench"], inner_info["internal_wrench"])
    env.close()


def test_cli_record_policies_are_the_classical_baselines() -> None:
    """The CLI's --policy choices (kept import-free) are agents.record's."""
    assert cli.RECORD_POLICIES == RECORD_POLICIES


@pytest.mark.parametrize("policy, mismatch", [("cascade", "nominal"), ("cascade_pi_mfid", "randomized")])
def test_record_round_trip(tmp_path: Path, capsys: pytest.CaptureFixture[str], policy: str, mismatch: str) -> None:
    """`coop-envs record` writes 2 episodes; loaded back, the env recovered from the dataset's spec and
    reset with the first episode's seed reproduces its observations, rewards and infos bit for bit
    under its actions; the actions are the controller's (not zero) and within the action space."""
    out = tmp_path / "datasets" / f"short-{policy}-v0"
    assert main(["record", "--policy", policy, "--scenario", str(_short_scenario(tmp_path)), "--mismatch",
                 mismatch, "--episodes", "2", "--seed", "5", "--out", str(out)]) == 0
    assert f"wrote {out}: 2 episodes, {2 * round(SHORT * 1000)} steps" in capsys.readouterr().out
    dataset = minari.MinariDataset(out / "data")
    assert dataset.total_episodes == 2 and dataset.storage.metadata["algorithm_name"] == policy
    seeds = [int(m["seed"]) for m in dataset.storage.get_episode_metadata([0, 1])]
    assert seeds == [5, 6]
    episode = dataset[0]
    assert episode.observations.shape == (len(episode) + 1, *dataset.observation_space.shape)
    assert np.abs(episode.actions).max() > 0.0 and dataset.action_space.contains(episode.actions[0])
    assert episode.truncations[-1] and not episode.terminations.any()
    infos = episode.infos
    assert set(infos) == {"reward_terms", "internal_wrench", "contact_force", "position_error", "rotation_error",
                          "diverged", "termination_reason", "mujoco_warnings", "time", "plant"}
    assert infos["time"].shape == (len(episode) + 1,) and infos["termination_reason"][-1] == b"time_limit"
    np.testing.assert_allclose(sum(infos["reward_terms"].values())[1:], episode.rewards, rtol=1e-12)

    env = dataset.recover_environment()
    obs, _ = env.reset(seed=seeds[0])
    observations, rewards, times = [obs], [], [0.0]
    for action in episode.actions:
        obs, reward, terminated, truncated, info = env.step(action)
        observations.append(obs)
        rewards.append(reward)
        times.append(info["time"])
    np.testing.assert_array_equal(np.stack(observations), episode.observations)
    np.testing.assert_array_equal(rewards, episode.rewards)
    np.testing.assert_array_equal(times, infos["time"])
    assert truncated and not terminated
    env.close()
    if mismatch == "randomized":  # each episode its own plant, drawn from its seed
        plants = [dataset[k].infos["plant"]["link_mass_factor"][0] for k in (0, 1)]
        assert plants[0] != plants[1]


@pytest.mark.parametrize("argv, message", [
    (["--out", "{tmp}/not_an_id"], "expected a directory named NAME-vVERSION"),
    (["--out", "{tmp}/exists-v0"], "expected a new directory"),
    (["--out", "{tmp}/x-v0", "--scenario", "report_translation"], "expected a scenario for arms with joints"),
    (["--out", "{tmp}/x-v0", "--mismatch", "no_such_mismatch"], "no_such_mismatch"),
    (["--out", "{tmp}/x-v0", "--episodes", "0"], "expected an integer from 1 to 1000000"),
])
def test_record_bad_input_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str],
                                      message: str) -> None:
    """Bad record arguments end in one `coop-envs record: error:` line, exit 2, nothing written."""
    (tmp_path / "exists-v0").mkdir()
    argv = [a.format(tmp=tmp_path) for a in argv]
    try:
        status = main(["record", *argv])
    except SystemExit as exc:  # argparse's own errors
        status = exc.code
    err = capsys.readouterr().err.strip()
    assert status == 2 and message in err and len(err.splitlines()) == 1, err
    assert err.startswith("coop-envs record: error:")
    assert not (tmp_path / "x-v0").exists()
