"""The counterfactual base rollout of CoopImpedanceResidual-v1 (``reward_baseline="counterfactual"``):
the base controller alone on the episode's plant and seed (the twin, a residual env with the zero
action), its per-decision tracking terms, and the reward's improvement terms over it (see
:mod:`coop_envs.agents.residual_env`). :class:`Counterfactual` is re-exported from
:mod:`coop_envs.agents.residual_env`.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import numpy as np
from coop_envs.agents.mismatch import MismatchConfig
from coop_envs.baselines.fused import RESIDUAL_TERMS
from numpy.typing import NDArray

if TYPE_CHECKING:
    from coop_envs.agents.residual_env import CoopImpedanceResidualEnv

Array = NDArray[np.float64]

TRACKING_TERMS = ("internal_wrench", "contact_force", "pose")


class Counterfactual:
    """The twin of one residual env: run at reset on the reference path, on the fast path at the first
    decision whose action can move the plant (:attr:`pending` until then, the seed in :attr:`seed`);
    with only the gated wall channels the action is inert until contact is commanded
    (:attr:`inert_until_contact`): until then the plant is the base's own, bit for bit.

    Args:
        env: the residual env whose episodes it shadows.
        env_class: the class of the twin (built once, at its first run, and reused across plants).
    """

    def __init__(self, env: CoopImpedanceResidualEnv, env_class: type[CoopImpedanceResidualEnv]) -> None:
        cfg = env.config
        self.env_class = env_class
        self.twin: CoopImpedanceResidualEnv | None = None
        self.pending = False
        self.seed = 0
        self.inert_until_contact = (cfg.residual == "setpoint" and cfg.gating and not cfg.torque_channel
                                    and set(cfg.setpoint_channels) == {"wall"})
        self.base_terms = np.zeros((env.decisions_per_episode, len(TRACKING_TERMS)))
        self.base_scale = np.ones((2, len(TRACKING_TERMS)))
        # The twin's per-decision reward-term sums and contact flags of its compiled episode (twin_episode).
        self.sums = np.zeros((env.decisions_per_episode, len(RESIDUAL_TERMS)))
        self.flags = np.zeros(env.decisions_per_episode, dtype=np.bool_)

    def schedule(self, env: CoopImpedanceResidualEnv, inner_seed: int) -> None:
        """At ``env``'s reset (before its plant env's): run now (reference path) or at the first decision
        that needs it (fast path, :meth:`due`)."""
        if env.fast:
            self.pending, self.seed = True, inner_seed
        else:
            self.run(env, inner_seed)

    def due(self, contact: bool) -> bool:
        """Whether the pending twin must run before this decision (``contact``: contact commanded)."""
        return self.pending and (contact or not self.inert_until_contact)

    def run(self, env: CoopImpedanceResidualEnv, inner_seed: int) -> None:
        """Run the base controller alone on ``env``'s episode plant and seed ``inner_seed``; keep its
        per-decision tracking terms and their per-phase mean magnitudes (the reward's normalisation)."""
        self.pending = False
        cfg = env.config
        twin_mismatch = MismatchConfig(name=env.mismatch.name, plant=env.plant)
        if self.twin is None:
            twin_cfg = dataclasses.replace(
                cfg, residual="joint_torque", reward_baseline="none", curriculum=None, history=0, features=False
            )
            self.twin = self.env_class(twin_cfg, mismatch=twin_mismatch, controller=env.controller_config,
                                       fast=env.fast)
        elif self.twin.plant != env.plant:  # built once: its reset below switches it to this plant
            self.twin.mismatch = twin_mismatch
        twin = self.twin
        twin.reset(seed=inner_seed)
        terms = self.base_terms
        if twin._loop is not None and twin._loop.available(twin.inner):
            k = twin_episode(twin, terms, self.sums, self.flags)
            phase = self.flags.astype(int)
        else:
            k, phase = stepped_twin_episode(twin, terms)
        floor = np.asarray(cfg.reward_floor)
        for p in (0, 1):
            sel = phase[:k] == p
            mean = np.abs(terms[:k][sel]).mean(axis=0) if sel.any() else floor
            self.base_scale[p] = np.maximum(mean, floor)
        for j in range(k, len(terms)):  # the base ended early: its phase scale stands in
            terms[j] = -self.base_scale[phase[k - 1]]

    def improve(self, terms: dict[str, float], decision: int, contact_end: bool, harm_weight: float) -> None:
        """Replace the tracking terms of decision ``decision`` (0-based) by their improvement over the
        base rollout, normalised by the base's phase scale (``contact_end``: contact commanded at the
        decision's end; a negative term times ``harm_weight``).

        While the twin is pending (fast path) the plant has run the base's own steps so far, so every
        improvement is (x - x) / scale = 0.0, the value the twin's terms would give, bit for bit."""
        if self.pending:
            for name in TRACKING_TERMS:
                terms[name] = 0.0
            return
        k = min(decision, len(self.base_terms) - 1)
        scale = self.base_scale[int(contact_end)].tolist()  # Python floats: the same IEEE arithmetic, faster
        base = self.base_terms[k].tolist()
        for j, name in enumerate(TRACKING_TERMS):
            gain = (terms[name] - base[j]) / scale[j]
            terms[name] = gain if gain >= 0.0 else harm_weight * gain

    def close(self) -> None:
        """Close the twin."""
        if self.twin is not None:
            self.twin.close()


def twin_episode(twin: CoopImpedanceResidualEnv, terms: Array, sums: Array, flags: NDArray[np.bool_]) -> int:
    """``twin``'s episode (just reset, zero action) in one compiled call
    (:meth:`coop_envs.baselines.fused.FusedLoop.episode_sums`): its per-decision tracking terms into
    ``terms``, reward-term sums into ``sums`` and contact-phase flags into ``flags``; returns the
    decisions taken. The same bits as :func:`stepped_twin_episode` (tests/test_residual.py)."""
    assert twin._loop is not None
    k = twin._loop.episode_sums(twin.inner, twin.steps_per_decision, twin._base, twin._reward_vector,
                                twin._ref_contact_z, sums, flags)
    twin._needs_reset = True
    terms[:k] = sums[:k, : len(TRACKING_TERMS)] / twin.steps_per_decision
    return k


def stepped_twin_episode(twin: CoopImpedanceResidualEnv, terms: Array) -> tuple[int, NDArray[np.int_]]:
    """:func:`twin_episode` by ``step`` calls with a zero action (the reference, and the path where
    the fused loop is not available): (decisions taken, contact-phase flag per decision)."""
    zero = np.zeros(twin.action_space.shape, np.float32)
    phase = np.zeros(len(terms), dtype=int)
    k = 0
    while k < len(terms):
        _, _, terminated, truncated, info = twin.step(zero)
        terms[k] = [info["reward_terms"][t] for t in TRACKING_TERMS]
        phase[k] = int(twin._contact)
        k += 1
        if terminated or truncated:
            break
    return k, phase
