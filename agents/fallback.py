"""Fallback to the base controller outside the training envelope (a Simplex-style switch).

A residual policy is a network fitted on the observations training produced; on a plant beyond the
training ranges it extrapolates, and there the learned correction can hurt where the base controller
alone would not (docs/residual_rl.md, "Why the learned part adds little").
The envelope is the training run's own observation statistics, the running mean and variance
VecNormalize kept (:class:`stable_baselines3.common.running_mean_std.RunningMeanStd`): a decision is
*inside* when every observation entry lies within ``sigma`` standard deviations of its training mean
(a NaN entry is outside). Outside, the residual is zero and the base controller acts alone for that
decision (the residual env's zero action is the base bit for bit). The check is per decision and
holds no state.

``TrainConfig.fallback_sigma`` sets ``sigma`` (None: no fallback). It applies when the policy is
deployed (:func:`coop_envs.agents.evaluate.load_policy`) and in the do-no-harm validation during
training, never to the actions training collects (PPO's updates assume the policy's own actions).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from coop_envs.errors import ConfigError

if TYPE_CHECKING:
    from stable_baselines3.common.running_mean_std import RunningMeanStd

Act = Callable[[NDArray[np.float32]], NDArray[np.float32]]


class Fallback:
    """The envelope test of one policy, and its counts (see the module docstring).

    ``mean``, ``var``: the training statistics of each observation entry (VecNormalize's ``obs_rms``);
    ``epsilon``: VecNormalize's, so that the standard deviation is the one it normalised with,
    sqrt(var + epsilon); ``sigma`` [standard deviations] > 0 (``math.inf``: never outside).
    """

    def __init__(self, mean: NDArray[np.float64], var: NDArray[np.float64], epsilon: float, sigma: float) -> None:
        if not sigma > 0.0:  # NaN fails too; math.inf is an envelope that never triggers
            raise ConfigError(f"fallback_sigma: expected a value > 0, got {sigma}")
        if mean.shape != var.shape or mean.ndim != 1:
            raise ConfigError(f"fallback: expected mean and var of one shape (n,), got {mean.shape} and {var.shape}")
        half = sigma * np.sqrt(var + epsilon)
        self.low, self.high = mean - half, mean + half
        self.sigma = sigma
        self.decisions = 0  # decisions checked
        self.fallbacks = 0  # of those, outside the envelope

    @classmethod
    def from_running_stats(cls, obs_rms: RunningMeanStd, epsilon: float, sigma: float) -> Fallback:
        """From a VecNormalize's ``obs_rms`` and ``epsilon`` (a copy: later updates do not move the envelope)."""
        return cls(np.array(obs_rms.mean, float), np.array(obs_rms.var, float), epsilon, sigma)

    def outside(self, obs: NDArray[np.float32]) -> bool:
        """True when some entry of the raw (unnormalised) observation ``obs`` leaves the envelope or is
        NaN; counts the decision."""
        out = not bool(np.all((obs >= self.low) & (obs <= self.high)))
        self.decisions += 1
        self.fallbacks += out
        return out

    @property
    def fraction(self) -> float:
        """The fraction of checked decisions that fell back (0 before any)."""
        return self.fallbacks / self.decisions if self.decisions else 0.0

    def reset_counts(self) -> None:
        """Zero the counts (e.g. between evaluations of separate plants)."""
        self.decisions = self.fallbacks = 0

    def wrap(self, act: Act) -> Act:
        """``act`` with the fallback: its action inside the envelope, zeros (the base alone) outside."""

        def gated(obs: NDArray[np.float32]) -> NDArray[np.float32]:
            a = act(obs)
            return np.zeros_like(a) if self.outside(obs) else a

        return gated
