"""The package's small exception hierarchy.

Every error raised at the package boundary derives from :class:`CoopEnvsError`; those that are
also about a bad value derive from :class:`ValueError` too, so ``except ValueError`` keeps working.
"""

from __future__ import annotations


class CoopEnvsError(Exception):
    """Base class of every error this package raises on purpose."""


class ConfigError(CoopEnvsError, ValueError):
    """A configuration (YAML file or dataclass field) is malformed: unknown key, bad type or value."""


class UnknownNameError(CoopEnvsError, KeyError):
    """A named item (scenario, controller config, mismatch) does not exist."""

    def __str__(self) -> str:  # KeyError quotes its message; keep it readable.
        return str(self.args[0]) if self.args else ""


class InvalidActionError(CoopEnvsError, ValueError):
    """An action has the wrong shape or type, or non-finite entries."""


class SimulationDivergedError(CoopEnvsError, RuntimeError):
    """The physics produced a non-finite state or raised a MuJoCo warning."""


class RenderingError(CoopEnvsError, RuntimeError):
    """Rendering is impossible here (no working OpenGL backend); the message says what to install."""
