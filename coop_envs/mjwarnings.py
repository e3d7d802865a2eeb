"""MuJoCo's warnings ("Nan, Inf or huge value in QACC ...", "Too many contacts ...") go to the env's
``info["mujoco_warnings"]`` instead of the user's console.

MuJoCo prints a warning through a process-wide handler (``mju_user_warning``). :func:`install`
(called by every env) replaces it with one that collects the text; the env takes the messages
raised during a step (:func:`take`) into its info. The env already handles the instabilities
(``physics.step`` detects them through ``MjData.warning`` and restores the state).
"""

from __future__ import annotations

import mujoco

DIVERGENCE_WARNING_TYPES = (
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_BADQACC,
)
"""The MuJoCo warnings that mark a diverged step (``CoopPhysics.step`` restores the state on them)."""
DIVERGENCE_WARNINGS = tuple(int(w) for w in DIVERGENCE_WARNING_TYPES)
"""Their indices into ``MjData.warning`` (the compiled core checks these)."""

_messages: list[str] = []


def _collect(message: str) -> None:
    _messages.append(message)


def install() -> None:
    """Route MuJoCo's warnings into the collector (process-wide; idempotent)."""
    mujoco.set_mju_user_warning(_collect)


def take() -> tuple[str, ...]:
    """The warnings raised since the last call, oldest first; clears them."""
    if not _messages:
        return ()
    out = tuple(_messages)
    _messages.clear()
    return out
