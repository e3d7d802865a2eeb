"""`coop-envs evaluate --policy residual --model zero --variant V`: the base variant reaches the agent's env
and every classical baseline (their controllers, and the physics: the opposite phase of actuator_gain ends
the robust base and not robust-contact-ff); refused for a trained agent."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from coop_envs.agents.evaluate import (
    DEFAULT_BASELINES,
    ZERO_RESIDUAL,
    agent_env_config,
    baseline_controller,
    baseline_envs,
    evaluate_agent,
    evaluation_env_config,
)
from coop_envs.agents.mismatch import MismatchConfig, PlantMismatch, load_mismatch
from coop_envs.baselines.config import controller_variant, load_controller_config

from coop_envs.cli import main
from coop_envs.errors import ConfigError


def test_variant_reaches_every_baseline_controller() -> None:
    """With variant robust-contact-ff every baseline's controller is its adaptation of the scenario's
    controller as robust-contact-ff (desired contact force fed forward), field by field."""
    env_config = evaluation_env_config(ZERO_RESIDUAL, variant="robust-contact-ff")
    assert env_config.variant == "robust-contact-ff"
    envs = baseline_envs(env_config, load_mismatch("nominal"))
    assert tuple(envs) == DEFAULT_BASELINES
    for name, env in envs.items():
        want = baseline_controller(name, controller_variant(load_controller_config(env.scenario.controller),
                                                             "robust-contact-ff"))
        got = env.controller_config
        assert got == want.for_scene(env.nominal_scene), name
        assert got.motion.wrench_feedforward == "desired_contact" and got.orientation_error == "log", name


def test_variant_changes_the_outcome_on_opposite_phase_gains() -> None:
    """Motor gains 0.9, 1.1, 0.9, ... (the opposite phase of the shipped actuator_gain; docs/robust_base.md,
    per-joint gains): the robust base ends the episode (seed 1000, not held out), robust-contact-ff completes
    it; agent (zero residual) and cascade are the same episode on either variant."""
    mm = MismatchConfig(name="gain_opposite", plant=PlantMismatch(actuator_gain=(0.9, 1.1, 0.9, 1.1, 0.9, 1.1)))
    ended = {}
    for variant in ("robust", "robust-contact-ff"):
        doc, _ = evaluate_agent(ZERO_RESIDUAL, mm, 1, 0, variant=variant, baselines=("cascade",), seed_base=1000)
        assert doc["variant"] == variant and doc["seeds"] == [1000]
        agent, cascade = doc["per_episode"]["agent"][0], doc["per_episode"]["cascade"][0]
        assert agent == cascade
        ended[variant] = (cascade["terminated"], cascade["duration"])
    assert ended["robust"][0] == 1.0 and ended["robust"][1] < 1.0
    assert ended["robust-contact-ff"] == (0.0, pytest.approx(1.5))


def test_cli_zero_residual_with_variant_records_it(tmp_path: Path, short_wall_scenario: str) -> None:
    """`evaluate --policy residual --model zero --variant robust-contact-ff` on the shipped actuator_gain:
    evaluation.json records the variant; every policy completes the (short) episode."""
    assert main(["evaluate", "--policy", "residual", "--model", "zero", "--variant", "robust-contact-ff",
                 "--mismatch", "actuator_gain", "--scenario", short_wall_scenario, "--episodes", "1",
                 "--out", str(tmp_path)]) == 0
    doc = json.loads((tmp_path / "evaluation.json").read_text())["actuator_gain"]
    assert doc["variant"] == "robust-contact-ff" and doc["seeds"] == [100_000]
    assert list(doc["per_episode"]) == ["agent", *DEFAULT_BASELINES]
    assert all(eps[0]["terminated"] == 0.0 for eps in doc["per_episode"].values())


def test_variant_refused_for_a_trained_agent(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A trained agent's base is its run's: --variant with it is one 'expected ..., got ...' line, exit 2,
    before any episode; the library raises the same ConfigError."""
    shipped = Path(__file__).parents[1] / "agents" / "trained" / "scratch_ppo" / "model.zip"
    with pytest.raises(ConfigError, match=r"--variant: expected --model zero .*, got the agent .*scratch_ppo"):
        agent_env_config(shipped, variant="robust-contact-ff")
    with pytest.raises(SystemExit) as exit_info:
        raise SystemExit(main(["evaluate", "--policy", "residual", "--model", "scratch_ppo", "--variant",
                               "robust-contact-ff", "--out", str(tmp_path / "e")]))
    assert exit_info.value.code == 2
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and lines[0].startswith(
        "coop-envs evaluate: error: --variant: expected --model zero (a trained agent's base is its run's), got "
        "the agent "), lines
    assert "trained on variant 'robust'" in lines[0]
    assert not (tmp_path / "e" / "evaluation.json").exists()
