"""Constrained residual learning: PPO-Lagrangian (``TrainConfig.constraint``).

The weighted-sum reward of :mod:`coop_envs.agents.residual_env` lets the learner buy contact force with
internal wrench: with the counterfactual reward both are improvements over the base on the same
plant and seed, and their sum is all PPO sees. Here one tracking term (``ConstraintConfig.term``,
by default the internal wrench) leaves the reward and becomes a **cost**, its signed degradation
relative to the base per decision, c = -(improvement term) (> 0: worse than the base, < 0: better),
and the constraint is E[c] <= ``budget`` (0: on average no worse than the base). As in PPO-Lagrangian
(Ray, Achiam and Amodei, "Benchmarking Safe Exploration in Deep RL", 2019, Safety Gym; OmniSafe's
``PPOLag``) a multiplier lambda >= 0 prices the cost and is updated by projected dual gradient ascent
once per PPO iteration on the rollout's mean cost:

    lambda <- max(0, lambda + lr * (mean cost of the rollout - budget)),

and the reward PPO sees is r - lambda c, where r is the env's reward without the constrained term.
It is the single-critic form (one value function of r - lambda c, as the task's brief asks), not
OmniSafe's separate cost critic.

:class:`LagrangianReward` is the per-worker gym wrapper that forms that reward: its ``reward_terms``
are the env's with the constrained term replaced by ``constraint`` = -lambda c, so its reward is still
the sum of its named terms; ``info["cost_terms"]`` holds c. :func:`dual_ascent_callback` is the SB3
callback that collects the costs of a rollout, updates lambda at its end, sets it in every worker
(``env_method``), logs ``constraint/lambda`` and ``constraint/mean_cost`` to TensorBoard and appends
them to the run's ``constraint.json``. lambda is kept on the model (:data:`MULTIPLIER_ATTRIBUTE`), so
every checkpoint and ``model.zip`` holds it and a resumed run continues from it.

The cost needs ``env.harm_weight`` = 1: a harm weight would price the same degradation a second time
(the term then equals the improvement exactly and c = -term).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import gymnasium as gym
import numpy as np

from coop_envs.config import non_negative, positive
from coop_envs.errors import ConfigError
from coop_envs.paths import atomic_write_text

MULTIPLIER_ATTRIBUTE = "lagrange_multiplier"  # on the SB3 model: saved with every checkpoint
CONSTRAINT_TERM = "constraint"  # the wrapper's reward term -lambda c
CURVE_FILE = "constraint.json"  # per PPO iteration: decisions, mean cost, lambda after the update


@dataclass(frozen=True)
class ConstraintConfig:
    """The PPO-Lagrangian constraint (module docstring). ``term``: the tracking term whose degradation
    relative to the base is the cost; ``budget``: the bound on the mean cost per decision (0: no worse
    than the base); ``lr``: the dual ascent step per unit of violation and iteration; ``initial``:
    lambda at the start (1 with ``harm_weight`` 1 gives exactly the weighted-sum reward)."""

    term: Literal["internal_wrench", "contact_force", "pose"] = "internal_wrench"
    budget: float = 0.0
    lr: float = 1.0
    initial: float = 1.0

    def __post_init__(self) -> None:
        if not math.isfinite(self.budget):
            raise ConfigError(f"budget: expected a finite number, got {self.budget!r}")
        positive("lr", self.lr)
        non_negative("initial", self.initial)


def dual_update(multiplier: float, mean_cost: float, constraint: ConstraintConfig) -> float:
    """One projected dual ascent step: max(0, lambda + lr (mean cost - budget)); NaN is refused."""
    if not math.isfinite(mean_cost):
        raise ValueError(f"constraint: expected a finite mean cost, got {mean_cost!r}")
    return max(0.0, multiplier + constraint.lr * (mean_cost - constraint.budget))


class LagrangianReward(gym.Wrapper):  # type: ignore[type-arg]
    """The reward r - lambda c of PPO-Lagrangian on one worker env (module docstring).

    ``info["reward_terms"]``: the env's terms without ``constraint.term``, plus ``constraint`` =
    -lambda c (the reward is their sum); ``info["cost_terms"]``: {term: c}, c = -(the env's term)."""

    def __init__(self, env: gym.Env, constraint: ConstraintConfig) -> None:  # type: ignore[type-arg]
        super().__init__(env)
        self.term = constraint.term
        self.multiplier = constraint.initial

    def set_multiplier(self, value: float) -> None:
        if not (math.isfinite(value) and value >= 0.0):
            raise ValueError(f"multiplier: expected a finite number >= 0, got {value!r}")
        self.multiplier = float(value)

    def _split(self, info: dict[str, Any]) -> dict[str, Any]:
        terms = dict(info["reward_terms"])
        cost = -terms.pop(self.term)
        terms[CONSTRAINT_TERM] = -self.multiplier * cost
        return {**info, "reward_terms": terms, "cost_terms": {self.term: cost}}

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        return obs, self._split(info)

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        obs, _, terminated, truncated, info = self.env.step(action)
        info = self._split(info)
        return obs, float(sum(info["reward_terms"].values())), terminated, truncated, info


def dual_ascent_callback(constraint: ConstraintConfig, out_dir: Path) -> Any:
    """The SB3 callback of the dual ascent (module docstring); ``out_dir``: where ``constraint.json`` goes."""
    from stable_baselines3.common.callbacks import BaseCallback

    class DualAscent(BaseCallback):
        def _on_training_start(self) -> None:
            self.multiplier = float(getattr(self.model, MULTIPLIER_ATTRIBUTE, constraint.initial))
            self.costs: list[float] = []
            path = out_dir / CURVE_FILE
            done = self.model.num_timesteps
            # a resumed run keeps the iterations its checkpoint had seen
            self.curve = [row for row in json.loads(path.read_text()) if row["decisions"] <= done] \
                if path.exists() and done > 0 else []
            self._push()

        def _push(self) -> None:
            setattr(self.model, MULTIPLIER_ATTRIBUTE, self.multiplier)
            self.training_env.env_method("set_multiplier", self.multiplier)

        def _on_step(self) -> bool:
            self.costs.extend(float(info["cost_terms"][constraint.term]) for info in self.locals["infos"])
            return True

        def _on_rollout_end(self) -> None:
            if not self.costs:
                return
            mean = float(np.mean(self.costs))
            self.costs = []
            self.multiplier = dual_update(self.multiplier, mean, constraint)
            self._push()
            self.logger.record("constraint/mean_cost", mean)
            self.logger.record("constraint/lambda", self.multiplier)
            row = {"decisions": int(self.model.num_timesteps), "mean_cost": mean, "lambda": self.multiplier}
            self.curve.append(row)
            atomic_write_text(out_dir / CURVE_FILE, json.dumps(self.curve, indent=2))

    return DualAscent()
