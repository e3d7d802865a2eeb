"""The policy interface every agent of the suite shares, and its wrapper around a stateful controller.

A controller has ``compute(obs) -> physical command`` (one observation) and ``reset()``; the policy
divides by the env's action scale. ``act(obs)`` is not clipped (the env clips and counts it in
``info["action_clipped"]``); ``predict`` is SB3-compatible, takes one observation or a batch (one
controller state per batch index, reset where ``episode_start`` is True) and clips to [-1, 1].
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Generic, Protocol, TypeVar

import numpy as np
from numpy.typing import NDArray

from coop_envs.errors import ConfigError

_OBS_DTYPES = (np.dtype(np.float32), np.dtype(np.float64))


def kernel_observation(obs: NDArray[Any], shape: tuple[int, ...]) -> NDArray[Any]:
    """``obs`` as a compiled controller step takes it: a C-contiguous float32 or float64 array (others
    converted to float64, which is exact for float32); raises ConfigError unless its shape is ``shape``."""
    o = obs
    if type(o) is not np.ndarray or o.dtype not in _OBS_DTYPES or not o.flags.c_contiguous:
        o = np.ascontiguousarray(o, dtype=float)
    if o.shape != shape:
        raise ConfigError(f"observation: expected shape {shape}, got {o.shape}")
    return o


class Controller(Protocol):
    """A stateful controller for one env instance."""

    def reset(self) -> None: ...

    def compute(self, obs: NDArray[Any]) -> NDArray[np.float64]: ...


C = TypeVar("C", bound=Controller)


class ControllerPolicy(Generic[C]):
    """A policy over normalised actions from a controller factory and the physical action scale."""

    def __init__(self, make_controller: Callable[[], C], action_scale: NDArray[np.float64]) -> None:
        self._make = make_controller
        self._controllers: list[C] = [make_controller()]
        self._scale = np.asarray(action_scale, dtype=float)

    @property
    def controller(self) -> C:
        """The controller of batch index 0 (the one ``act`` uses)."""
        return self._controllers[0]

    def reset(self, seed: int | None = None) -> None:
        """Start a new episode (the controllers are deterministic: ``seed`` is accepted and unused)."""
        del seed
        for c in self._controllers:
            c.reset()

    def act(self, obs: NDArray[Any]) -> NDArray[np.float32]:
        """Normalised action (command / action scale) for one observation; may exceed [-1, 1]."""
        return (self._controllers[0].compute(obs) / self._scale).astype(np.float32)

    def predict(
        self,
        observation: NDArray[Any],
        state: Any = None,
        episode_start: NDArray[np.bool_] | None = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.float32], Any]:
        """SB3-style ``predict``: actions clipped to [-1, 1] for one observation or a batch."""
        del deterministic
        obs = np.asarray(observation)
        batch = obs.reshape(-1, obs.shape[-1])
        while len(self._controllers) < len(batch):
            self._controllers.append(self._make())
        starts = np.zeros(len(batch), bool) if episode_start is None else np.broadcast_to(episode_start, len(batch))
        out = np.empty((len(batch), len(self._scale)), np.float32)
        for k, row in enumerate(batch):
            if starts[k]:
                self._controllers[k].reset()
            out[k] = np.clip(self._controllers[k].compute(row) / self._scale, -1.0, 1.0)
        return (out[0] if obs.ndim == 1 else out), state
