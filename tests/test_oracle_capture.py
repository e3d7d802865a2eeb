"""``coop-envs experiment oracle-capture`` (agents/experiments/oracle_capture.py) on a real pair: a
1-draw, budget-2 oracle run and a 1-episode evaluate run of the shipped agent on the short wall
scenario, same --seed. Checks that the pairing holds on real output (the oracle's base is evaluate's
cascade_pi_mfid, bit for bit), that the gains are the oracle table's and evaluate's, and that a
mismatched pair is refused."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest
from coop_envs.agents.evaluate import PRIMARY_METRICS
from coop_envs.agents.experiments.oracle_capture import capture_rows, paired_draws

from coop_envs.cli import main
from coop_envs.errors import ConfigError

AGENT = "residual_mfid_ppo_fallback"


@pytest.fixture(scope="module")
def pair(short_wall_scenario: str, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    out = tmp_path_factory.mktemp("capture")
    common = ["--mismatch", "randomized_heldout", "--episodes", "1", "--seed", "0", "--scenario", short_wall_scenario]
    assert main(["oracle", "--model", AGENT, "--budget", "2", *common, "--out", str(out / "o")]) == 0
    assert main(["evaluate", "--policy", "residual", "--model", AGENT, *common, "--out", str(out / "e")]) == 0
    return out / "o" / "oracle.json", out / "e" / "evaluation.json"


def _docs(pair: tuple[Path, Path]) -> tuple[dict[str, Any], dict[str, Any]]:
    return (json.loads(pair[0].read_text())["mismatches"]["randomized_heldout"],
            json.loads(pair[1].read_text())["randomized_heldout"])


def test_capture_on_a_real_pair(pair: tuple[Path, Path], capsys: pytest.CaptureFixture[str]) -> None:
    oracle, evaluation = _docs(pair)
    d = paired_draws(oracle, evaluation)[0]
    assert d["base"] == evaluation["per_episode"]["cascade_pi_mfid"][0]  # the same draw, bit for bit
    rows = capture_rows(oracle, evaluation)
    assert [r["type"] for r in rows] == [r["type"] for r in oracle["table"]]  # the oracle table's rows
    for r, t in zip(rows, oracle["table"], strict=True):
        for m, short in zip(PRIMARY_METRICS, ("contact_force", "internal_wrench"), strict=True):
            assert r[f"oracle_gain_{m}"] == t[f"oracle_gain_{short}"]
            assert r[f"oracle_iqm_gain_{m}"] == t[f"oracle_iqm_gain_{short}"]
            # one draw: the ratio of means and the per-draw IQM are both 1 - agent / base
            agent = 1.0 - evaluation["per_episode"]["agent"][0][m] / d["base"][m]
            assert r[f"agent_gain_{m}"] == pytest.approx(agent, rel=1e-12)
            assert r[f"agent_iqm_gain_{m}"] == pytest.approx(agent, rel=1e-12)
            o = r[f"oracle_gain_{m}"]
            assert (math.isnan(r[f"captured_gain_{m}"]) if o <= 0
                    else r[f"captured_gain_{m}"] == pytest.approx(agent / o, rel=1e-12))
        assert r["ended_early"] == {"base": int(d["base"]["terminated"]), "oracle": int(d["oracle"]["terminated"]),
                                    "agent": int(d["agent"]["terminated"])}
    assert main(["experiment", "oracle-capture", str(pair[0]), str(pair[1])]) == 0
    assert "| randomized_heldout | 1 |" in capsys.readouterr().out


def test_a_mismatched_pair_is_refused(pair: tuple[Path, Path], tmp_path: Path,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    """Another seed, or base metrics that differ (another draw or another code), stop the experiment."""
    oracle, evaluation = _docs(pair)
    with pytest.raises(ConfigError, match="expected evaluate's seeds to start with the oracle's"):
        paired_draws(oracle, evaluation | {"seeds": [s + 1 for s in evaluation["seeds"]]})
    base = evaluation["per_episode"]["cascade_pi_mfid"]
    moved = [base[0] | {PRIMARY_METRICS[0]: base[0][PRIMARY_METRICS[0]] * (1 + 1e-12)}]
    bad = evaluation | {"per_episode": evaluation["per_episode"] | {"cascade_pi_mfid": moved}}
    with pytest.raises(ConfigError, match=r"metrics .* to equal the oracle's base"):
        paired_draws(oracle, bad)
    path = tmp_path / "evaluation.json"
    path.write_text(json.dumps({"randomized_heldout": bad}))
    assert main(["experiment", "oracle-capture", str(pair[0]), str(path)]) == 2
    assert capsys.readouterr().err.startswith("coop-envs experiment: error: randomized_heldout, seed 100000")
