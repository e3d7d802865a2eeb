"""``coop-envs experiment pool --training-seeds``: several models of one design on the same episodes,
pooled over models x episodes with the plants resampled (agents/experiments/pool.py)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from coop_envs.agents.evaluate import METRICS, PRIMARY_METRICS, summarize
from coop_envs.agents.experiments.pool import across_models

BASELINES = ("cascade", "cascade_pi_mfid")


def _episode(rng: np.random.Generator, scale: float) -> dict[str, float]:
    ep = {m: float(scale * rng.lognormal(0.0, 0.5)) for m in METRICS}  # every metric evaluate summarises
    return ep | {"terminated": float(rng.random() < 0.2), "contact_force_settled": float(rng.random() < 0.5)}


def _run(tmp_path: Path, model: str, agent_scale: float, n: int = 8) -> Path:
    rng = np.random.default_rng(1)  # the baselines' episodes: the same in every run
    per = {b: [_episode(rng, 1.0 + k) for _ in range(n)] for k, b in enumerate(BASELINES)}
    rng = np.random.default_rng(2)
    per = {"agent": [_episode(rng, agent_scale) for _ in range(n)]} | per
    doc = {"held": {"model": model, "scenario": "s", "seeds": list(range(n)), "per_episode": per}}
    path = tmp_path / f"{model}.json"
    path.write_text(json.dumps(doc))
    return path


def test_one_model_gives_evaluate_s_statistics(tmp_path: Path) -> None:
    path = _run(tmp_path, "a", 0.9)
    pooled = across_models([path])["held"]
    per = json.loads(path.read_text())["held"]["per_episode"]
    ref = summarize(per, progress=False)
    for m in PRIMARY_METRICS:
        r = pooled[m]["intervals"]
        assert r["agent"][0] == pytest.approx(ref[m]["agent"]["iqm"], rel=1e-12)
        for b in BASELINES:
            assert r[f"gain/{b}"][0] == pytest.approx(ref[m]["improvement_over"][b]["iqm"], rel=1e-12)
            assert r[f"p/{b}"][0] == pytest.approx(ref[m]["improvement_over"][b]["probability"], rel=1e-12)


def test_a_copy_of_a_model_adds_no_information(tmp_path: Path) -> None:
    """Two identical models on the same plants: the same IQM, gain and interval as one (the plants are
    resampled, not the models x episodes pairs)."""
    one = across_models([_run(tmp_path, "a", 0.9)])["held"]
    two = across_models([_run(tmp_path, "a", 0.9), _run(tmp_path, "a_copy", 0.9)])["held"]
    for m in PRIMARY_METRICS:
        for key, (value, ci) in one[m]["intervals"].items():
            assert two[m]["intervals"][key][0] == pytest.approx(value, rel=1e-12)
            assert two[m]["intervals"][key][1] == pytest.approx(ci, rel=1e-12)


def test_runs_must_share_episodes_and_baselines(tmp_path: Path) -> None:
    a = _run(tmp_path, "a", 0.9)
    with pytest.raises(SystemExit, match="distinct models"):
        across_models([a, a])
    b = _run(tmp_path, "b", 0.8)
    doc = json.loads(b.read_text())
    first = doc["held"]["per_episode"]["cascade"][0]
    first["terminated"] = 1.0 - first["terminated"]
    b.write_text(json.dumps(doc))
    with pytest.raises(SystemExit, match="baseline cascade differs"):
        across_models([a, b])
