"""coop-envs oracle (coop_envs.agents.oracle): the best constant residual per held-out draw, on a
short wall scenario (contact from 0.5 s to 0.7 s) so that an episode takes a fraction of a second."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from coop_envs.agents.evaluate import resolve_model
from coop_envs.agents.mismatch import load_mismatch
from coop_envs.agents.oracle import OracleSearch, objective, plant_groups, run_oracle, schedule_policy

from coop_envs.cli import main

AGENT = "residual_mfid_ppo_fallback"  # its action space: the two gated wall channels over cascade_pi_mfid


def test_oracle_never_worse_than_the_zero_residual_and_deterministic(short_wall_scenario: str) -> None:
    """On one heavy-links draw with a budget of 5 episodes: the oracle's cost is at most the zero
    residual's (1, it is a candidate); the same seed gives the same search; the zero residual is the
    base alone, bit-identical to the cascade_pi_mfid baseline on the same seed."""
    model = str(resolve_model(AGENT))
    search = OracleSearch(budget=5, sigma0=0.5)
    runs = [run_oracle(model, load_mismatch("heavy_links"), 1, 0, search, scenario=short_wall_scenario,
                       baselines=("cascade_pi_mfid",)) for _ in range(2)]
    d = runs[0]["draws"][0]
    assert d["episodes"] == 5 and runs[0]["action_size"] == 2 and len(d["action"]) == 1 and len(d["action"][0]) == 2
    assert d["cost"] <= objective(d["base"], d["base"]) == 1.0
    assert d["cost"] == objective(d["oracle"], d["base"])
    assert runs[0]["draws"] == runs[1]["draws"]
    assert d["classical"]["cascade_pi_mfid"] == d["base"] and d["best_classical"] == "cascade_pi_mfid"
    row = runs[0]["table"][0]
    assert row["classical_gain_contact_force"] == row["classical_gain_internal_wrench"] == 0.0
    assert 0.5 * (row["oracle_gain_contact_force"] + row["oracle_gain_internal_wrench"]) >= 0.0
    assert d["groups"] == ["link_mass_factor"] == list(plant_groups(load_mismatch("heavy_links").plant))


def test_schedule_policy_holds_each_segment_in_turn() -> None:
    """3 segments over 10 decisions: actions 0, 1, 2 over decisions 0-3, 4-6, 7-9; one segment is a constant."""
    act = schedule_policy(np.arange(3.0)[:, None], 10)
    assert [float(act(None)[0]) for _ in range(10)] == [0, 0, 0, 0, 1, 1, 1, 2, 2, 2]
    const = schedule_policy(np.array([[0.5, -0.5]]), 10)
    assert all(np.array_equal(const(None), np.float32([0.5, -0.5])) for _ in range(12))


def test_oracle_schedule_never_worse_than_the_zero_residual(short_wall_scenario: str) -> None:
    """A two-segment schedule (4 numbers) with a budget of 4 on a grasp-offset draw: cost <= 1, shape (2, 2)."""
    doc = run_oracle(str(resolve_model(AGENT)), load_mismatch("grasp_offset"), 1, 0,
                     OracleSearch(budget=4, segments=2), scenario=short_wall_scenario, baselines=("cascade",))
    d = doc["draws"][0]
    assert doc["segments"] == 2 and np.shape(d["action"]) == (2, 2) and d["episodes"] == 4
    assert d["cost"] <= 1.0 and d["cost"] == objective(d["oracle"], d["base"])


def test_oracle_cli(short_wall_scenario: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`coop-envs oracle` with a budget of 1 (the zero residual alone) writes oracle.json and the table:
    oracle gain exactly 0; bad input is one line, exit 2."""
    out = tmp_path / "o"
    assert main(["oracle", "--mismatch", "nominal", "--episodes", "1", "--budget", "1",
                 "--scenario", short_wall_scenario, "--out", str(out)]) == 0
    doc = json.loads((out / "oracle.json").read_text())["mismatches"]["nominal"]
    assert doc["table"][0]["oracle_gain_contact_force"] == doc["table"][0]["oracle_gain_internal_wrench"] == 0.0
    assert set(doc["draws"][0]["classical"]) == {"cascade", "cascade_pi", "cascade_fid", "cascade_pi_fid",
                                                 "cascade_mfid", "cascade_pi_mfid"}
    assert "oracle CF %" in capsys.readouterr().out
    with pytest.raises(SystemExit) as exc:
        main(["oracle", "--budget", "0"])
    assert exc.value.code == 2
    assert "argument --budget: expected an integer from 1 to 1000000, got '0'" in capsys.readouterr().err
    for args, message in ((["--sigma0", "2"], "sigma0: expected a step in (0, 1], got 2.0"),
                          (["--setpoint-channels", "wall", "pose"], "setpoint_channels: 'wall' is part of 'pose'")):
        assert main(["oracle", *args, "--out", str(tmp_path / "bad")]) == 2
        assert capsys.readouterr().err.startswith(f"coop-envs oracle: error: {message}")
