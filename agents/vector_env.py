"""Native vector envs: what ``gym.make_vec("CoopImpedanceResidual-v2", num_envs=N)`` (and the other ids) build.

:class:`CoopVectorEnv` is a Gymnasium :class:`~gymnasium.vector.VectorEnv` of N copies of one of the
suite's envs in this process, with Gymnasium 1.x's autoreset (``AutoresetMode.NEXT_STEP``: the step
after an env's terminal step resets it and returns the reset observation with reward 0 and
terminated = truncated = False), per-env seeds (an int seed gives env i the seed seed + i, a list one
seed each, as :class:`gymnasium.vector.SyncVectorEnv`), batched observations, rewards and flags,
and the infos as Gymnasium's vector info dicts (each key with its ``_key`` mask). Each copy draws its
own plant from its mismatch config at each reset, as the single env does.

:class:`CoopResidualVectorEnv` (the residual env's, registered as the spec's ``vector_entry_point``)
steps the decisions of all N envs in one compiled call (:class:`coop_envs.baselines.fused.FusedBatch`);
an env whose decision cannot run there (the reference path ``fast=False``, ``record=True``,
motion-capture noise, no compiled ``mj_step``) takes its own single-env path, that env only. The
results equal N single envs stepped with the same actions, bit for bit (tests/test_vector_env.py).

:class:`coop_envs.agents.sb3_vec_env.SB3VecEnv` adapts these to stable-baselines3's ``VecEnv``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from coop_envs.baselines.fused import FusedBatch
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numpy.typing import NDArray

from coop_envs.env import CoopImpedanceEnv

Step = tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]


def env_seeds(seed: int | Sequence[int | None] | None, n: int) -> list[int | None]:
    """Per-env reset seeds as SyncVectorEnv takes them: None (all None), an int s (s + i) or a list of n."""
    if seed is None:
        return [None] * n
    if isinstance(seed, int | np.integer):
        return [int(seed) + i for i in range(n)]
    seeds = list(seed)
    if len(seeds) != n:
        raise ValueError(f"seed: expected an int, None or a list of {n} seeds (num_envs), got {len(seeds)}")
    return seeds


class CoopVectorEnv(VectorEnv):
    """N copies of one of the suite's envs, stepped in this process (module docstring).

    Args:
        envs: the copies (the same observation and action spaces).
    """

    def __init__(self, envs: Sequence[gym.Env]) -> None:
        if not envs:
            raise ValueError("num_envs: expected at least 1 env, got 0")
        self.envs = list(envs)
        first = self.envs[0]
        for env in self.envs[1:]:
            if env.observation_space != first.observation_space or env.action_space != first.action_space:
                raise ValueError(f"envs: expected equal spaces, got {env.observation_space} / {env.action_space} "
                                 f"beside {first.observation_space} / {first.action_space}")
        self.num_envs = len(self.envs)
        self.single_observation_space = first.observation_space
        self.single_action_space = first.action_space
        self.observation_space = batch_space(first.observation_space, self.num_envs)
        self.action_space = batch_space(first.action_space, self.num_envs)
        self.metadata = {**first.metadata, "autoreset_mode": AutoresetMode.NEXT_STEP}
        self.render_mode = first.render_mode
        self.spec = None
        self._obs = np.zeros((self.num_envs, *first.observation_space.shape), first.observation_space.dtype)
        self._rewards = np.zeros(self.num_envs)
        self._terminated = np.zeros(self.num_envs, dtype=np.bool_)
        self._truncated = np.zeros(self.num_envs, dtype=np.bool_)
        self._autoreset = np.zeros(self.num_envs, dtype=np.bool_)

    # --- per-env lists (what SB3VecEnv uses) ---------------------------------------------------
    def reset_envs(self, seeds: Sequence[int | None], mask: NDArray[np.bool_] | None = None,
                   options: Sequence[dict[str, Any] | None] | None = None) -> list[dict[str, Any] | None]:
        """Reset the envs of ``mask`` (all when None) with their ``seeds`` (and ``options``, one per env);
        their observations go into the batch, their flags are cleared; returns their infos (None for an
        env not reset)."""
        infos: list[dict[str, Any] | None] = [None] * self.num_envs
        for i, env in enumerate(self.envs):
            if mask is None or mask[i]:
                self._obs[i], infos[i] = env.reset(seed=seeds[i], options=options[i] if options else None)
                self._terminated[i] = self._truncated[i] = self._autoreset[i] = False
        return infos

    def batch(self) -> tuple[NDArray[Any], NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_]]:
        """Copies of the last observations, rewards, terminated and truncated flags (one row per env)."""
        return self._obs.copy(), self._rewards.copy(), self._terminated.copy(), self._truncated.copy()

    def step_envs(self, actions: NDArray[Any], mask: NDArray[np.bool_]) -> list[dict[str, Any] | None]:
        """Step the envs of ``mask`` with their rows of ``actions``; observations, rewards and flags go into
        the batch; returns their infos (None for an env not stepped)."""
        index = np.flatnonzero(mask).tolist()
        infos: list[dict[str, Any] | None] = [None] * self.num_envs
        for i, (obs, reward, terminated, truncated, info) in zip(index, self._step_many(index, actions), strict=True):
            self._obs[i], self._rewards[i], infos[i] = obs, reward, info
            self._terminated[i], self._truncated[i] = terminated, truncated
        return infos

    def _step_many(self, index: list[int], actions: NDArray[Any]) -> list[Step]:
        """Each env of ``index`` stepped with its action (its own ``step``; subclasses batch this)."""
        return [self.envs[i].step(actions[i]) for i in index]

    # --- Gymnasium VectorEnv API ---------------------------------------------------------------
    def reset(self, *, seed: int | Sequence[int | None] | None = None, options: dict[str, Any] | None = None
              ) -> tuple[NDArray[Any], dict[str, Any]]:
        """Reset the envs (``options["reset_mask"]``: only those) with seeds as :func:`env_seeds`; the other
        options go to each env's reset."""
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        if mask is not None and (not isinstance(mask, np.ndarray) or mask.dtype != np.bool_
                                 or mask.shape != (self.num_envs,)):
            raise ValueError(f"options['reset_mask']: expected a bool array of shape ({self.num_envs},), got {mask!r}")
        env_infos = self.reset_envs(env_seeds(seed, self.num_envs), mask, [options or None] * self.num_envs)
        return self._obs.copy(), self._vector_info(env_infos)

    def step(self, actions: NDArray[Any]) -> tuple[NDArray[Any], NDArray[np.float64], NDArray[np.bool_],
                                                   NDArray[np.bool_], dict[str, Any]]:
        """Step every env; an env whose last step ended its episode is reset instead (NEXT_STEP autoreset:
        reward 0, not terminated nor truncated)."""
        actions = np.asarray(actions)
        if actions.shape[:1] != (self.num_envs,):
            raise ValueError(f"actions: expected shape {self.action_space.shape}, got {actions.shape}")
        due = self._autoreset.copy()
        infos = self.step_envs(actions, ~due)
        if due.any():
            for i, info in enumerate(self.reset_envs([None] * self.num_envs, due)):
                if info is not None:
                    infos[i] = info
            self._rewards[due] = 0.0
        self._autoreset = self._terminated | self._truncated
        return (*self.batch(), self._vector_info(infos))

    def _vector_info(self, infos: list[dict[str, Any] | None]) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for i, info in enumerate(infos):
            if info is not None:
                out = self._add_info(out, info, i)
        return out

    def render(self) -> tuple[Any, ...] | None:
        """Each env's frame."""
        return tuple(env.render() for env in self.envs)

    def close_extras(self, **kwargs: Any) -> None:
        """Close every env."""
        for env in self.envs:
            env.close()

    def call(self, name: str, *args: Any, **kwargs: Any) -> tuple[Any, ...]:
        """Each env's method ``name`` called with the arguments (or its attribute ``name``), as SyncVectorEnv."""
        out = []
        for env in self.envs:
            value = env.get_wrapper_attr(name)
            out.append(value(*args, **kwargs) if callable(value) else value)
        return tuple(out)

    def get_attr(self, name: str) -> tuple[Any, ...]:
        """Each env's attribute ``name``."""
        return tuple(env.get_wrapper_attr(name) for env in self.envs)

    def set_attr(self, name: str, values: Any) -> None:
        """Set attribute ``name`` of each env: to ``values[i]`` for a list or tuple of num_envs, else to ``values``."""
        if not isinstance(values, list | tuple):
            values = [values] * self.num_envs
        if len(values) != self.num_envs:
            raise ValueError(f"values: expected {self.num_envs} values (num_envs), got {len(values)}")
        for env, value in zip(self.envs, values, strict=True):
            env.set_wrapper_attrs(name, value)


class CoopResidualVectorEnv(CoopVectorEnv):
    """N :class:`coop_envs.agents.residual_env.CoopImpedanceResidualEnv`, their decisions in one compiled
    call (:class:`coop_envs.baselines.fused.FusedBatch`; module docstring)."""

    def __init__(self, envs: Sequence[gym.Env]) -> None:
        super().__init__(envs)
        self._batch = FusedBatch(self.num_envs)

    def _step_many(self, index: list[int], actions: NDArray[Any]) -> list[Step]:
        envs = [self.envs[i] for i in index]
        begun = [env.begin_decision(actions[i]) for i, env in zip(index, envs, strict=True)]
        results = self._batch.run([_job(env) if fused else None for env, fused in zip(envs, begun, strict=True)])
        return [env.end_decision(result) for env, result in zip(envs, results, strict=True)]


def _job(env: Any) -> tuple[Any, ...]:
    """A residual env's begun decision as a :meth:`coop_envs.baselines.fused.FusedBatch.run` job: the
    arguments its :meth:`coop_envs.baselines.fused.FusedLoop.decision` passes to ``run``."""
    loop = env._loop
    residual, wrench, _ = loop.decision_inputs(env)
    return (loop, env.inner, env.steps_per_decision, env._base, residual, wrench, env._reward_vector, env._residual)


def make_residual_vector_env(num_envs: int = 1, **kwargs: Any) -> CoopResidualVectorEnv:
    """The ``vector_entry_point`` of CoopImpedanceResidual-v0/v1/v2: ``num_envs`` residual envs built with
    ``kwargs`` (the id's defaults and ``gym.make_vec``'s keyword arguments)."""
    from coop_envs.agents.residual_env import CoopImpedanceResidualEnv

    return CoopResidualVectorEnv([CoopImpedanceResidualEnv(**kwargs) for _ in range(_count(num_envs))])


def make_vector_env(num_envs: int = 1, **kwargs: Any) -> CoopVectorEnv:
    """The ``vector_entry_point`` of CoopImpedance-v0/v1: ``num_envs`` envs built with ``kwargs``, each
    stepped by its own compiled step (one physics step per call; not batched)."""
    return CoopVectorEnv([CoopImpedanceEnv(**kwargs) for _ in range(_count(num_envs))])


def _count(num_envs: Any) -> int:
    if isinstance(num_envs, bool) or not isinstance(num_envs, int | np.integer) or num_envs < 1:
        raise ValueError(f"num_envs: expected a positive integer, got {num_envs!r}")
    return int(num_envs)
