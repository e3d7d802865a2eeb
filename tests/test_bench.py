"""``coop-envs bench``'s measurements run and return what their keys say (no timing is asserted: speed
is measured by the bench itself, never in a unit test)."""

from __future__ import annotations

import math

from coop_envs.agents import bench


def test_measure_returns_every_row_with_consistent_ratios() -> None:
    row = bench.measure("fast", 40)
    for key, value in row.items():
        assert math.isfinite(value) and value > 0, (key, value)
    assert row["ratio_residual_env_with_resets_to_mj_step"] == row["residual_with_resets_step_us"] / row["mj_step_us"]
    assert 0 < row["reset_fraction_of_episode"] < 1 and 0 < row["reset_v1_fraction_of_episode"] < 1
    # v1's episode also runs the counterfactual twin (a whole base episode), v2's does not
    assert row["residual_v1_with_resets_step_us"] > row["residual_with_resets_step_us"]


def test_vector_throughput_times_both_vector_envs() -> None:
    out = bench.vector_throughput(2, 40)
    assert out["vector_envs"] == 2
    for name in ("native", "dummy"):
        assert out[f"{name}_decisions_per_s"] > 0
        # the env's share of a step excludes the policy's inference
        assert out[f"{name}_env_decisions_per_s"] >= out[f"{name}_decisions_per_s"]
    assert math.isclose(out["ratio_native_to_dummy_decisions"],
                        out["native_decisions_per_s"] / out["dummy_decisions_per_s"])
