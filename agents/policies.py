"""An asymmetric actor-critic for PPO: the critic sees the plant's parameters, the actor does not.

With ``ResidualEnvConfig.privileged`` the residual env appends the plant's parameters (the
``privileged`` observation part, :func:`coop_envs.agents.residual_env.privileged_features`) to the
learner's observation. :class:`PrivilegedCriticPolicy` gives the value function the whole observation
and the policy the observation with those entries set to zero, so the action can depend on measured
signals only (on a real set-up the plant's parameters are unknown), while the advantage estimates
use a critic that knows which plant it is on (Pinto et al. 2018, "Asymmetric actor critic").

Selected by ``TrainConfig.privileged_critic`` (PPO only).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import torch
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, FlattenExtractor


class MaskedFlattenExtractor(BaseFeaturesExtractor):
    """The flat Box observation with the entries [start, stop) replaced by zeros (no parameters)."""

    def __init__(self, observation_space: gym.spaces.Box, hidden: tuple[int, int]) -> None:
        size = int(observation_space.shape[0])
        start, stop = hidden
        if not 0 <= start < stop <= size:
            raise ValueError(f"hidden: expected 0 <= start < stop <= {size}, got {hidden}")
        super().__init__(observation_space, size)
        mask = torch.ones(size)
        mask[start:stop] = 0.0
        self.register_buffer("mask", mask)

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        return torch.flatten(observations, start_dim=1) * self.mask


class PrivilegedCriticPolicy(ActorCriticPolicy):
    """SB3's MLP actor-critic with separate feature extractors: the actor's hides the observation's
    entries ``hidden`` = (start, stop), the critic's keeps them."""

    def __init__(self, observation_space: gym.spaces.Box, action_space: gym.spaces.Space, lr_schedule: Any,
                 hidden: tuple[int, int] = (0, 1), **kwargs: Any) -> None:
        self.hidden = (int(hidden[0]), int(hidden[1]))
        self._extractors_made = 0
        kwargs["share_features_extractor"] = False
        super().__init__(observation_space, action_space, lr_schedule, **kwargs)
        if not isinstance(self.pi_features_extractor, MaskedFlattenExtractor) or isinstance(
                self.vf_features_extractor, MaskedFlattenExtractor):
            raise RuntimeError("PrivilegedCriticPolicy: expected SB3 to make the actor's extractor first")

    def make_features_extractor(self) -> BaseFeaturesExtractor:
        """ActorCriticPolicy makes the actor's extractor first, then (not shared) the critic's."""
        self._extractors_made += 1
        if self._extractors_made == 1:
            return MaskedFlattenExtractor(self.observation_space, self.hidden)
        return FlattenExtractor(self.observation_space)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data["hidden"] = self.hidden
        return data
