"""Griffe extension for the API reference: the repository's ``baselines/`` and ``agents/`` directories
install as ``coop_envs.baselines`` and ``coop_envs.agents`` (pyproject's package-dir), which griffe's
static finder cannot see; mount them under the loaded ``coop_envs`` package."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import griffe

REPO = Path(__file__).resolve().parents[2]
MOUNTS = ("baselines", "agents")


class MountSubpackages(griffe.Extension):
    """Attach ``baselines`` and ``agents`` (loaded from the repository root) as members of ``coop_envs``,
    in the same modules collection (a re-export such as ``coop_envs.agents.residual_env.ResidualEnvConfig``
    resolves to its owning module's object)."""

    def on_package(self, *, pkg: griffe.Module, loader: griffe.GriffeLoader, **kwargs: Any) -> None:
        if pkg.name != "coop_envs":
            return
        for name in MOUNTS:
            # The loader's own collection, so that an alias (a re-export) resolves across the mount.
            pkg.set_member(name, griffe.load(name, search_paths=[str(REPO)], docstring_parser=loader.docstring_parser,
                                             modules_collection=loader.modules_collection))
