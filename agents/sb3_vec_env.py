"""A native vector env (:mod:`coop_envs.agents.vector_env`) as a stable-baselines3 ``VecEnv``: what
``coop-envs train`` uses with ``vec_env: native``."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from coop_envs.agents.vector_env import CoopVectorEnv
from numpy.typing import NDArray
from stable_baselines3.common.vec_env import VecEnv


class SB3VecEnv(VecEnv):  # type: ignore[misc]
    """A :class:`CoopVectorEnv` as stable-baselines3's ``VecEnv``: an env whose episode ends is reset in the
    same step (SB3's autoreset), its last observation in ``info["terminal_observation"]`` and
    ``info["TimeLimit.truncated"]`` set, as ``DummyVecEnv`` does; rewards float32 as there. Seeds set
    with :meth:`seed` apply to the next :meth:`reset` (SB3's convention)."""

    def __init__(self, venv: CoopVectorEnv) -> None:
        self.venv = venv  # before VecEnv's __init__, which reads the envs' render_mode through get_attr
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)
        self.metadata = venv.metadata
        self._actions: NDArray[Any] | None = None
        self._all = np.ones(venv.num_envs, dtype=np.bool_)

    def reset(self) -> NDArray[Any]:
        """Reset every env with the seeds (and options) set since the last reset."""
        infos = self.venv.reset_envs(self._seeds, None, [o or None for o in self._options])
        self.reset_infos = [info or {} for info in infos]
        self._reset_seeds()
        self._reset_options()
        return self.venv.batch()[0]

    def step_async(self, actions: NDArray[Any]) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> tuple[NDArray[Any], NDArray[np.float32], NDArray[np.bool_], list[dict[str, Any]]]:
        assert self._actions is not None, "step_wait before step_async"
        venv = self.venv
        infos = venv.step_envs(self._actions, self._all)
        obs, rewards, terminated, truncated = venv.batch()
        dones = terminated | truncated
        out: list[dict[str, Any]] = []
        for i, info in enumerate(infos):
            assert info is not None
            info["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
            if dones[i]:
                info["terminal_observation"] = obs[i]
            out.append(info)
        if dones.any():
            for i, info in enumerate(venv.reset_envs([None] * self.num_envs, dones)):
                if info is not None:
                    self.reset_infos[i] = info
            obs = venv.batch()[0]
        return obs, rewards.astype(np.float32), dones, out  # fresh dicts: no copy needed (DummyVecEnv reuses its)

    def close(self) -> None:
        self.venv.close()

    def get_images(self) -> Sequence[NDArray[Any] | None]:
        return list(self.venv.render() or ())

    def _targets(self, indices: Any) -> list[gym.Env]:
        return [self.venv.envs[i] for i in self._get_indices(indices)]

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        return [env.get_wrapper_attr(attr_name) for env in self._targets(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        for env in self._targets(indices):
            setattr(env, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: Any = None, **method_kwargs: Any) -> list[Any]:
        return [env.get_wrapper_attr(method_name)(*method_args, **method_kwargs) for env in self._targets(indices)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: Any = None) -> list[bool]:
        from stable_baselines3.common import env_util

        return [env_util.is_wrapped(env, wrapper_class) for env in self._targets(indices)]
