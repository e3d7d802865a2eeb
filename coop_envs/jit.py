"""Numba set-up shared by every compiled module of the suite (imported by ``coop_envs/__init__``,
so it runs before any ``@njit(cache=True)`` decorator; it imports nothing heavy itself).

- :func:`configure_cache`: Numba caches compiled code beside the source (``__pycache__``) or, if that
  is not writable, under the user's cache directory (``$XDG_CACHE_HOME`` or ``~/.cache``); with
  neither writable every ``cache=True`` decorator raises at import. Then the cache moves to a
  per-user temporary directory (``NUMBA_CACHE_DIR``), unless the user has set it.
- :func:`install_compile_notice`: one ``logging`` warning when Numba starts compiling this package's
  code from Python (the first use; later runs load the cache and say nothing);
  :func:`announce_compilation`: the CLI's one line instead.
"""

from __future__ import annotations

import logging
import os
import sys
import tempfile
from collections.abc import Iterable
from pathlib import Path
from typing import Any

PACKAGE_DIR = Path(__file__).resolve().parent


def _writable(directory: Path) -> bool:
    """True if a file can be created in ``directory`` (created with its parents if missing)."""
    try:
        directory.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=directory):
            return True
    except OSError:
        return False


def _user_cache_home() -> Path | None:
    """Numba's user-wide cache root (its appdirs rule on Linux: $XDG_CACHE_HOME, else ~/.cache)."""
    if os.environ.get("XDG_CACHE_HOME"):
        return Path(os.environ["XDG_CACHE_HOME"])
    home = os.environ.get("HOME")
    return Path(home) / ".cache" if home else None


def fallback_cache_dir(source_dirs: Iterable[Path], user_cache: Path | None) -> Path | None:
    """None if Numba's own cache locations work (every ``source_dirs/__pycache__`` writable, or
    ``user_cache/numba``); else a writable per-user temporary directory for ``NUMBA_CACHE_DIR``."""
    if all(_writable(d / "__pycache__") for d in source_dirs):
        return None
    if user_cache is not None and _writable(user_cache / "numba"):
        return None
    uid = os.getuid() if hasattr(os, "getuid") else "user"
    tmp = Path(tempfile.gettempdir()) / f"coop-envs-numba-cache-{uid}"
    return tmp if _writable(tmp) else None


def configure_cache() -> None:
    """Point ``NUMBA_CACHE_DIR`` at a temporary directory when Numba's own locations are not writable."""
    if "NUMBA_CACHE_DIR" in os.environ or "numba" in sys.modules:
        return
    sources = [PACKAGE_DIR, *(p for p in PACKAGE_DIR.iterdir() if (p / "__init__.py").exists())]
    fallback = fallback_cache_dir(sources, _user_cache_home())
    if fallback is not None:
        os.environ["NUMBA_CACHE_DIR"] = str(fallback)


NOTICE = "compiling the controller and env core with Numba (first use only, 1-4 minutes; cached afterwards)"
logger = logging.getLogger("coop_envs")
_notice: dict[str, Any] = {"installed": False, "done": False, "emit": None}


def install_compile_notice() -> None:
    """Announce, once per process, that Numba starts compiling this package's code (a cold cache; a
    warm one loads and says nothing): a ``logging`` WARNING on the ``coop_envs`` logger (shown on stderr
    when logging is not configured), or the CLI's line (:func:`announce_compilation`). Called at import
    by the modules defining compiled code (``core``, ``chain``, ``baselines.linalg``, which every
    other compiled module imports); idempotent."""
    if _notice["installed"]:
        return
    _notice["installed"] = True
    from numba.core import event

    class Announce(event.Listener):  # type: ignore[misc]
        def on_start(self, ev: event.Event) -> None:
            dispatcher = (ev.data or {}).get("dispatcher")
            func = getattr(dispatcher, "py_func", None)
            module = getattr(func, "__module__", "") or ""
            if not _notice["done"] and module.startswith("coop_envs"):
                _notice["done"] = True
                emit = _notice["emit"]
                if emit is None:
                    logger.warning("coop_envs: %s, starting with %s.%s", NOTICE, module, func.__qualname__)
                else:
                    emit()

        def on_end(self, ev: event.Event) -> None:
            pass

    event.register("numba:compile", Announce())


def announce_compilation(message: str = "compiling the controller with Numba (first run only, 1-2 minutes)") -> None:
    """The CLI's notice: print ``coop-envs: MESSAGE ...`` to stderr once, when Numba first compiles code of
    this package (instead of :func:`install_compile_notice`'s log record)."""
    _notice["emit"] = lambda: print(f"coop-envs: {message} ...", file=sys.stderr, flush=True)
    install_compile_notice()
