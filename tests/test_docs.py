"""Every README and docs code block runs (issue 24), and the README's Quick start is what CI runs.

Fenced ``python`` and ``bash`` blocks of README.md and docs/**/*.md run, in a fresh temporary
directory: the python blocks of one page in one interpreter, each in a fresh namespace (the imports
are paid once), every bash block in its own shell with ``-euo pipefail``. A block preceded by the line
``<!-- test: skip (REASON) -->`` is skipped; the reason is required (see SKIPPED for the list: training
runs, installs, Ray, timing runs and multi-episode evaluations, each covered by its own test or by
.ci/run). Other languages (yaml, text) are not run.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
PAGES = [REPO / "README.md", *sorted(p for p in (REPO / "docs").rglob("*.md") if "_hooks" not in p.parts)]
FENCE = re.compile(r"^```(\w+)[^\n]*\n(.*?)^```$", re.MULTILINE | re.DOTALL)
SKIP = re.compile(r"<!-- test: skip \((.+?)\) -->\s*$")


@dataclass(frozen=True)
class Block:
    page: Path
    line: int
    language: str
    code: str
    skip: str | None  # the reason, when marked skipped

    @property
    def id(self) -> str:
        return f"{self.page.relative_to(REPO)}:{self.line}"


def blocks(page: Path) -> list[Block]:
    text = page.read_text()
    out = []
    for m in FENCE.finditer(text):
        before = text[: m.start()].rstrip("\n").rsplit("\n", 1)[-1]
        skip = SKIP.match(before)
        out.append(Block(page, text.count("\n", 0, m.start()) + 1, m.group(1), m.group(2),
                         skip.group(1) if skip else None))
    return out


ALL = [b for p in PAGES for b in blocks(p)]
SKIPPED = {b.id: b.skip for b in ALL if b.skip is not None}
PYTHON_PAGES = sorted({b.page for b in ALL if b.language == "python" and b.skip is None})
BASH = [b for b in ALL if b.language == "bash" and b.skip is None]


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"  # coop-envs of this venv
    env.setdefault("MPLBACKEND", "Agg")
    return env


RUNNER = """
import sys, traceback
blocks = {blocks!r}
for where, code in blocks:
    try:
        exec(compile(code, where, "exec"), {{"__name__": "__main__"}})
    except BaseException:
        traceback.print_exc()
        sys.exit(f"block {{where}} failed")
"""


@pytest.mark.parametrize("page", PYTHON_PAGES, ids=[str(p.relative_to(REPO)) for p in PYTHON_PAGES])
def test_python_blocks_run(page: Path, tmp_path: Path) -> None:
    code = [(b.id, b.code) for b in blocks(page) if b.language == "python" and b.skip is None]
    run = subprocess.run([sys.executable, "-c", RUNNER.format(blocks=code)], cwd=tmp_path, env=_env(),
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]


@pytest.mark.parametrize("block", BASH, ids=[b.id for b in BASH])
def test_bash_blocks_run(block: Block, tmp_path: Path) -> None:
    run = subprocess.run(["bash", "-euo", "pipefail", "-c", block.code], cwd=tmp_path, env=_env(),
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]


def test_every_block_is_run_or_skipped_with_a_reason() -> None:
    """The extractor sees the blocks (a page without any would hide a broken fence) and every skip has
    a reason; the skipped ones are listed in the test output."""
    assert len(ALL) > 20 and len(BASH) >= 1 and len(PYTHON_PAGES) >= 5
    for where, reason in SKIPPED.items():
        assert len(reason) > 10, where
    print("\n".join(f"skipped {k}: {v}" for k, v in SKIPPED.items()))


def test_readme_is_a_front_page_and_its_quick_start_is_what_ci_runs() -> None:
    """README <= 200 lines; its first code block holds exactly the two commands of .ci/run."""
    readme = (REPO / "README.md").read_text()
    assert len(readme.splitlines()) <= 200
    first = blocks(REPO / "README.md")[0]
    commands = [line for line in first.code.splitlines() if line.strip()]
    assert first.language == "bash" and len(commands) == 2, commands
    ci = (REPO / ".ci" / "run").read_text().splitlines()
    assert commands[0] in ci and commands[1] in ci, commands
    assert "coop-envs evaluate" in commands[0] and "pytest" in commands[1]
    assert "mkdocs build --strict" in ci and "bash .ci/screenshots ci_output/screenshots" in ci


def test_sweep_config_example_is_a_valid_sweep_config(tmp_path: Path) -> None:
    """The YAML example of docs/sweeps.md loads as a strict SweepConfig and validates."""
    from coop_envs.agents.sweep import load_sweep_config, validate

    (example,) = [b for b in blocks(REPO / "docs" / "sweeps.md") if b.language == "yaml"]
    path = tmp_path / "example.yaml"
    path.write_text(example.code)
    validate(load_sweep_config(str(path)))
