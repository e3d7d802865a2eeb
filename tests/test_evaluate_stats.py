"""coop-envs evaluate's statistics on real episodes: identical policies compare as exact ties, the
whole-episode metrics equal the run's for an episode that ran to the end, the rates are 0/1."""

from __future__ import annotations

import numpy as np
import pytest
from coop_envs.agents.evaluate import evaluate_agent


def test_zero_residual_ties_with_its_base(short_wall_scenario: str) -> None:
    """The zero residual over the plain cascade against the cascade baseline, 3 held-out draws:
    the same episodes, so probability of improvement 1/2 (all ties), improvements 0 with a point CI."""
    doc, _ = evaluate_agent("zero", "randomized_heldout", 3, 0, scenario=short_wall_scenario, baselines=("cascade",))
    s = doc["summary"]
    assert list(s)[:2] == ["contact_force_error_rms_horizon", "internal_wrench_error_rms_horizon"]
    for m in ("contact_force_error_rms_horizon", "internal_wrench_error_rms_horizon", "episode_return"):
        c = s[m]["improvement_over"]["cascade"]
        assert c["probability"] == 0.5 and c["probability_ci95"] == (0.5, 0.5)
        assert c["mean"] == c["iqm"] == 0.0 and c["ci95"] == (0.0, 0.0) and c["n"] == 3
        assert s[m]["agent"] == s[m]["cascade"]
    for ep in doc["per_episode"]["agent"]:
        assert ep["contact_force_settled"] in (0.0, 1.0)
        if not ep["terminated"]:
            assert ep["contact_force_error_rms_horizon"] == pytest.approx(ep["contact_force_error_rms"], rel=1e-12)
    assert s["terminated"]["agent"]["mean"] == np.mean([ep["terminated"] for ep in doc["per_episode"]["agent"]])
