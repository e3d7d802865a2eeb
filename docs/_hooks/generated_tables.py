"""MkDocs hook: tables generated from the code at build time, so the pages cannot drift from it.

A page line ``<!-- generated: NAME -->`` is replaced by the table NAME:

- ``observation CoopImpedance-v0``: :func:`coop_envs.observation.observation_layout` for two Philips (or UR5)
  arms, two Pandas and four ideal arms;
- ``observation CoopImpedanceResidual-v0``: :func:`coop_envs.agents.residual_env.residual_observation_layout`
  for the recommended agent's env (the two wall set-point channels) and the default env (all 22);
- ``experiments``: the registry of ``coop-envs experiment`` (:data:`coop_envs.agents.experiments.EXPERIMENTS`).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

MARKER = re.compile(r"^<!-- generated: (.+?) -->$", re.MULTILINE)


def _slice(s: slice) -> str:
    return f"{s.start}:{s.stop}"


def _table(layouts: dict[str, Any]) -> str:
    """One row per part (in observation order, parts of any layout merged in place), one column per layout."""
    names: list[str] = []
    for lay in layouts.values():
        at = 0
        for n in lay.slices:
            if n in names:
                at = names.index(n) + 1
            else:
                names.insert(at, n)
                at += 1
    rows = ["| part | " + " | ".join(f"{k}: slice (size)" for k in layouts) + " |", "|---" * (1 + len(layouts)) + "|"]
    for n in names:
        cells = [f"`{_slice(lay.slices[n])}` ({lay.slices[n].stop - lay.slices[n].start})" if n in lay.slices else "–"
                 for lay in layouts.values()]
        rows.append(f"| `{n}` | " + " | ".join(cells) + " |")
    rows.append("| **total** | " + " | ".join(f"**{lay.size}**" for lay in layouts.values()) + " |")
    return "\n".join(rows)


def _coop_observation() -> str:
    from coop_envs.observation import observation_layout

    layouts = {"2 Philips or UR5 arms": observation_layout(2, "philips"), "2 Pandas": observation_layout(2, "panda"),
               "4 ideal arms": observation_layout(4, "ideal")}
    return _table(layouts)


def _residual_observation() -> str:
    from coop_envs.agents.residual_env import residual_observation_layout

    layouts = {"recommended agent (wall channels, A = 2)": residual_observation_layout(2, 2, 8, True),
               "default env (all set-point channels, A = 22)": residual_observation_layout(2, 22, 8, True),
               "no history, no features, joint torques (scratch_ppo)": residual_observation_layout(2, 12, 0, False)}
    return _table(layouts)


def _experiments() -> str:
    from coop_envs.agents.experiments import EXPERIMENTS, GROUPS

    rows = ["| group | experiment | what it isolates |", "|---|---|---|"]
    for group, what in GROUPS.items():
        for e in EXPERIMENTS.values():
            if e.group == group:
                rows.append(f"| {group}: {what} | `{e.name}` | {e.summary} |")
    return "\n".join(rows)


TABLES = {
    "observation CoopImpedance-v0": _coop_observation,
    "observation CoopImpedanceResidual-v0": _residual_observation,
    "experiments": _experiments,
}


class _SourceTree:
    """Import finder for a checkout without an install: the packages of pyproject's
    ``[tool.setuptools.package-dir]`` (``coop_envs.baselines`` in ``baselines/``, ...) from the checkout."""

    def __init__(self, root: Path) -> None:
        import tomllib

        mapping = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]["package-dir"]
        self.dirs = {name: root / where for name, where in mapping.items() if name != where}

    def find_spec(self, fullname: str, path: Any = None, target: Any = None) -> Any:
        import importlib.util

        where = self.dirs.get(fullname)
        if where is None:
            return None
        return importlib.util.spec_from_file_location(fullname, where / "__init__.py",
                                                      submodule_search_locations=[str(where)])


def on_config(config: Any, **kwargs: Any) -> Any:
    """Make the package the tables come from importable: the installed one, else this checkout's source tree
    (its dependencies must be installed); fail at once, in one line, when neither imports."""
    import importlib
    import importlib.util
    import sys

    if importlib.util.find_spec("coop_envs") is None:
        root = Path(config["config_file_path"]).resolve().parent
        sys.path.insert(0, str(root))
        sys.meta_path.insert(0, _SourceTree(root))
    try:
        importlib.import_module("coop_envs.agents.experiments")
    except ImportError as exc:
        from mkdocs.exceptions import PluginError

        raise PluginError("generated tables: expected coop_envs and its dependencies importable "
                          f"(pip install -e \".[docs]\"), got {exc}") from exc
    return config


def on_page_markdown(markdown: str, **kwargs: Any) -> str:
    def table(match: re.Match[str]) -> str:
        name = match.group(1)
        if name not in TABLES:
            raise KeyError(f"generated table: expected one of {sorted(TABLES)}, got {name!r}")
        return TABLES[name]()

    return MARKER.sub(table, markdown)
