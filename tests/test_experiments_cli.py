"""The experiments entry point (coop_envs.agents.experiments, `coop-envs experiment`): every registered
experiment resolves to importable code with its own options, the listing is grouped, bad names exit 2."""

from __future__ import annotations

import pytest
from coop_envs.agents.experiments import EXPERIMENTS, GROUPS, listing, run_experiment

from coop_envs.cli import main


def test_listing_groups_every_experiment() -> None:
    text = listing()
    assert {e.group for e in EXPERIMENTS.values()} == set(GROUPS)
    for e in EXPERIMENTS.values():
        assert f"  {e.name} " in text
    assert main(["experiment"]) == 0


@pytest.mark.parametrize("name", sorted(EXPERIMENTS))
def test_every_experiment_imports_and_parses_its_options(name: str, capsys: pytest.CaptureFixture[str]) -> None:
    """`coop-envs experiment NAME --help` reaches the experiment's own parser (its module imports)."""
    with pytest.raises(SystemExit) as exit_info:
        run_experiment(name, ["--help"])
    assert exit_info.value.code == 0
    assert "usage:" in capsys.readouterr().out


def test_unknown_experiment_is_one_line_and_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["experiment", "nope"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("coop-envs experiment: error: unknown experiment 'nope'; valid names:")
