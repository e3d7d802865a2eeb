"""PPO-Lagrangian (coop_envs.agents.constrained): the wrapper's reward is the sum of its named terms and
the weighted sum at lambda = 1; the dual ascent raises lambda when the rollout's mean cost exceeds the
budget and drives it to 0 when the constraint holds, in a real training run; the config is strict."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from coop_envs.agents.constrained import (
    CURVE_FILE,
    MULTIPLIER_ATTRIBUTE,
    ConstraintConfig,
    LagrangianReward,
    dual_update,
)
from coop_envs.agents.residual_env import CoopImpedanceResidualEnv
from coop_envs.agents.run_config import TrainConfig, load_train_config
from coop_envs.agents.train import train
from stable_baselines3 import PPO

from coop_envs.errors import ConfigError

# The shipped design's env (gated wall channels over cascade_pi_mfid, counterfactual reward) on the
# nominal plant without the random initial offset; 75 decisions per episode, contact commanded at 0.5 s.
ENV = dataclasses.replace(load_train_config("residual_mfid_ppo_fallback").env, mismatch="nominal",
                          curriculum=None, initial_offset_std=(0.0, 0.0))
HARMFUL = np.array([1.0, -1.0], np.float32)  # both wall channels at their limits


def _steps(env: object, seed: int, decisions: int) -> list[tuple[float, dict]]:
    env.reset(seed=seed)  # type: ignore[attr-defined]
    return [env.step(HARMFUL)[1::3] for _ in range(decisions)]  # type: ignore[attr-defined]


def test_lagrangian_reward_is_its_terms_and_the_weighted_sum_at_lambda_one() -> None:
    plain = CoopImpedanceResidualEnv(ENV)
    wrapped = LagrangianReward(CoopImpedanceResidualEnv(ENV), ConstraintConfig())
    ref = _steps(plain, 95000, 45)
    for multiplier in (1.0, 0.0, 3.5):
        wrapped.set_multiplier(multiplier)
        out = _steps(wrapped, 95000, 45)
        costs = []
        for (r_env, info_env), (r, info) in zip(ref, out, strict=True):
            terms = info["reward_terms"]
            assert r == sum(terms.values())  # the reward is its named terms' sum, exactly
            assert set(terms) == {"contact_force", "pose", "residual", "termination", "constraint"}
            cost = info["cost_terms"]["internal_wrench"]
            assert cost == -info_env["reward_terms"]["internal_wrench"]
            assert terms["constraint"] == -multiplier * cost
            assert r == pytest.approx(r_env - info_env["reward_terms"]["internal_wrench"] - multiplier * cost,
                                      abs=1e-12)
            costs.append(cost)
        assert any(c != 0.0 for c in costs[25:])  # after the contact command the full action moves the wrench
        assert all(c == 0.0 for c in costs[:20])  # gated: free motion is the base's, no cost
    with pytest.raises(ValueError, match="expected a finite number >= 0"):
        wrapped.set_multiplier(float("nan"))


def test_dual_update_is_projected_gradient_ascent() -> None:
    c = ConstraintConfig(budget=0.1, lr=2.0, initial=0.5)
    assert dual_update(0.5, 0.3, c) == pytest.approx(0.9)
    assert dual_update(0.5, 0.0, c) == pytest.approx(0.3)
    assert dual_update(0.1, -1.0, c) == 0.0  # projected onto lambda >= 0
    with pytest.raises(ValueError, match="finite mean cost"):
        dual_update(0.5, float("nan"), c)


def _config(budget: float, initial: float) -> TrainConfig:
    """3 PPO iterations of one 75-decision episode each; exploration std e^-6 (residuals of ~0.25% of
    their range: the cost of exploration stays far below 1 per decision)."""
    return TrainConfig(
        name="lagrangian", algorithm="PPO", env=ENV, total_timesteps=225, n_envs=1, net_arch=(16, 16), n_steps=75,
        batch_size=25, n_epochs=1, log_std_init=-6.0, checkpoint_every=75, progress_bar=False, normalize=True,
        constraint=ConstraintConfig(budget=budget, lr=0.5, initial=initial),
    )


def _run(tmp_path: Path, budget: float, initial: float) -> list[dict]:
    """A real PPO-Lagrangian run (:func:`_config`): its logged lambdas, checked against the update rule."""
    config = _config(budget, initial)
    model = train(config, tmp_path)
    curve = json.loads((tmp_path / CURVE_FILE).read_text())
    assert [row["decisions"] for row in curve] == [75, 150, 225]
    lam = initial
    for row in curve:  # the logged lambdas follow the update from the logged mean costs
        lam = dual_update(lam, row["mean_cost"], config.constraint)
        assert row["lambda"] == lam
    assert getattr(PPO.load(model, device="cpu"), MULTIPLIER_ATTRIBUTE) == lam  # saved with the model
    return curve


def test_lambda_rises_while_the_cost_exceeds_the_budget(tmp_path: Path) -> None:
    # budget -1: the constraint asks for the base's whole internal-wrench error removed at every decision
    curve = _run(tmp_path, budget=-1.0, initial=0.0)
    assert all(row["mean_cost"] > -1.0 for row in curve)
    lambdas = [row["lambda"] for row in curve]
    assert 0.0 < lambdas[0] < lambdas[1] < lambdas[2]


def test_a_resumed_run_continues_lambda(tmp_path: Path) -> None:
    config = _config(budget=-1.0, initial=0.0)
    full = _run(tmp_path / "full", budget=-1.0, initial=0.0)
    part = tmp_path / "part"
    train(dataclasses.replace(config, total_timesteps=150), part)
    train(config, part, resume=part / "checkpoints" / "model_150_steps.zip")
    curve = json.loads((part / CURVE_FILE).read_text())
    assert curve[:2] == full[:2]  # the iterations before the checkpoint, kept
    # after it: lambda continues from the checkpoint's (1.0 here; restarted from `initial` it would read ~0.5);
    # the resumed rollout matches to ~1e-6 in the parameters (tests/test_train_robust.py), not bit for bit
    assert curve[2]["decisions"] == 225 and curve[2]["lambda"] == pytest.approx(full[2]["lambda"], abs=1e-3)


def test_lambda_falls_to_zero_once_the_constraint_holds(tmp_path: Path) -> None:
    # budget 1: satisfied by any policy that does not double the base's error on average
    curve = _run(tmp_path, budget=1.0, initial=0.8)
    assert all(row["mean_cost"] < 1.0 for row in curve)
    lambdas = [row["lambda"] for row in curve]
    assert lambdas[0] < 0.8 and lambdas[-1] == 0.0


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"constraint": {"term": "internal_wrench", "budjet": 0.0}}, "budjet"),
        ({"constraint": {"term": "torque"}}, "torque"),
        ({"constraint": {"lr": 0.0}}, r"constraint: lr: expected a positive number"),
        ({"constraint": {"initial": -1.0}}, r"constraint: initial"),
        ({"constraint": {"budget": float("nan")}}, r"constraint(\.budget)?: (budget: )?expected a finite number"),
        ({"algorithm": "SAC"}, "constraint: expected algorithm PPO"),
        ({"env": {"mismatch": "randomized", "reward_baseline": "none"}}, "constraint: expected algorithm PPO"),
        ({"env": {"mismatch": "randomized", "harm_weight": 2.0}}, "harm_weight 2.0"),
    ],
)
def test_constraint_config_is_strict(tmp_path: Path, change: dict, message: str) -> None:
    import yaml

    data = {"name": "x", "algorithm": "PPO", "env": {"mismatch": "randomized"}, "constraint": {}} | change
    path = tmp_path / "x.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=message):
        load_train_config(path)


def test_the_lagrangian_design_differs_from_the_weighted_sum_only_by_its_constraint() -> None:
    lagrangian = load_train_config("residual_mfid_ppo_lagrangian")
    weighted = load_train_config("residual_mfid_ppo_fallback")
    assert lagrangian.constraint is not None and lagrangian.constraint.term == "internal_wrench"
    assert lagrangian.constraint.budget == 0.0
    same = dataclasses.replace(lagrangian, name=weighted.name, description=weighted.description, constraint=None)
    assert same == weighted


def test_the_sweep_trains_the_shipped_designs() -> None:
    from coop_envs.agents.sweep import base_train_config, load_sweep_config, trial_train_config

    sweep = load_sweep_config("residual_designs_3seeds")
    base = base_train_config(sweep)
    trials = {v: trial_train_config(sweep, base, {"variant": v, "seed": 1}) for v in sweep.variants}
    assert trials["weighted_sum"].constraint is None
    assert trials["lagrangian"].constraint == load_train_config("residual_mfid_ppo_lagrangian").constraint
    assert dataclasses.replace(trials["lagrangian"], constraint=None) == trials["weighted_sum"]
