"""Tests of the installed layout (issue 8): the wheel's contents, one-way package imports, a CLI whose
``--help`` imports nothing heavy, and the Numba cache fallback. The wheel installed into a fresh venv
and run from outside the repository is .ci/wheel_test (CI runs it after the suite)."""

from __future__ import annotations

import ast
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from coop_envs.jit import fallback_cache_dir

REPO = Path(__file__).resolve().parent.parent
# Layers, lowest first: a module may import only its own layer and the ones below.
LAYERS = (("coop_envs", REPO / "coop_envs"), ("coop_envs.baselines", REPO / "baselines"),
          ("coop_envs.agents", REPO / "agents"))
COMPOSITION_ROOT = REPO / "coop_envs" / "cli.py"
HEAVY = ("numpy", "gymnasium", "mujoco", "numba", "pinocchio", "torch", "stable_baselines3", "ray", "scipy",
         "matplotlib")


def _imported_names(path: Path) -> set[str]:
    """Every module name an ``import`` / ``from ... import`` anywhere in ``path`` names (also inside functions)."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
            names.update(f"{node.module}.{alias.name}" for alias in node.names)
    return names


@pytest.mark.parametrize("layer", range(len(LAYERS)), ids=[name for name, _ in LAYERS])
def test_no_upward_imports_in_source(layer: int) -> None:
    """No module of a layer imports (even lazily, inside a function) a higher layer; only the CLI composes."""
    higher = [name for name, _ in LAYERS[layer + 1:]]
    offenders = []
    for path in sorted(LAYERS[layer][1].glob("*.py")):
        if path == COMPOSITION_ROOT:
            continue
        for name in _imported_names(path):
            if any(name == h or name.startswith(h + ".") for h in higher):
                offenders.append(f"{path.relative_to(REPO)} imports {name}")
    assert not offenders, offenders


BLOCKER = """
import importlib, importlib.abc, pkgutil, sys
blocked = {blocked!r}
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if any(name == b or name.startswith(b + ".") for b in blocked):
            raise ImportError(f"upward import of {{name}}")
sys.meta_path.insert(0, Block())
package = importlib.import_module({package!r})
for info in pkgutil.iter_modules(package.__path__):
    full = f"{{package.__name__}}.{{info.name}}"
    if full != "coop_envs.cli" and not info.ispkg:
        importlib.import_module(full)
assert not [m for m in sys.modules if any(m == b or m.startswith(b + ".") for b in blocked)]
print("ok")
"""


@pytest.mark.parametrize("layer", range(len(LAYERS)), ids=[name for name, _ in LAYERS])
def test_each_package_imports_with_the_higher_ones_absent(layer: int) -> None:
    """Importing every module of a package works with the higher packages made unimportable."""
    package = LAYERS[layer][0]
    blocked = [name for name, _ in LAYERS[layer + 1:]]
    script = BLOCKER.format(blocked=blocked, package=package)
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0 and result.stdout.strip() == "ok", result.stderr[-2000:]


def test_help_imports_nothing_heavy() -> None:
    """`coop-envs --help` and every subcommand's --help import none of MuJoCo, Numba, Pinocchio, torch,
    SB3, Ray, SciPy or Matplotlib (they are imported inside the commands). Gymnasium and NumPy are: the
    package registers its env ids with Gymnasium's ``register`` at import."""
    script = (
        "import sys\nfrom coop_envs.cli import main\n"
        "for argv in (['--help'], ['evaluate', '--help'], ['train', '--help'], ['study', 'allocator', '--help']):\n"
        "    try:\n        main(argv)\n    except SystemExit:\n        pass\n"
        f"print(sorted(m for m in {HEAVY!r} if m in sys.modules))\n"
    )
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, check=True)
    assert result.stdout.strip().splitlines()[-1] == "['gymnasium', 'numpy']"


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The project's wheel, built from the repository as `python -m build --wheel` does."""
    out = tmp_path_factory.mktemp("dist")
    subprocess.run([sys.executable, "-m", "build", "--wheel", "--outdir", str(out), str(REPO)],
                   check=True, capture_output=True, timeout=600)
    (path,) = out.glob("coop_envs-*.whl")
    return path


def test_envs_register_whichever_is_imported_first() -> None:
    """gym.make finds both env ids whether coop_envs or gymnasium is imported first, and via "coop_envs:ID"."""
    for script in ("import coop_envs\nimport gymnasium as gym", "import gymnasium as gym\nimport coop_envs",
                   "import gymnasium as gym\ngym.make('coop_envs:CoopImpedance-v1')"):
        check = script + "\nprint(all(i in gym.registry for i in ('CoopImpedance-v1', 'CoopImpedanceResidual-v1')))"
        out = subprocess.run([sys.executable, "-c", check], capture_output=True, text=True, timeout=300, check=True)
        assert out.stdout.strip() == "True", script


def test_wheel_installs_only_coop_envs_at_top_level(wheel: Path) -> None:
    """The wheel's only top-level package is coop_envs (no `agents`, `baselines`, `configs` to collide with)."""
    names = zipfile.ZipFile(wheel).namelist()
    top = {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")}
    assert top == {"coop_envs"}
    expected = {"coop_envs/baselines/cascade.py", "coop_envs/agents/train.py", "coop_envs/configs/__init__.py"}
    assert expected <= set(names)


def test_wheel_ships_every_config_and_trained_agent(wheel: Path) -> None:
    """Every configs/**.yaml and every file of every agents/trained/NAME/ (model, VecNormalize statistics,
    config, run records) is package data."""
    names = set(zipfile.ZipFile(wheel).namelist())
    configs = {f"coop_envs/configs/{p.relative_to(REPO / 'configs')}" for p in (REPO / "configs").rglob("*.yaml")}
    agents = {
        f"coop_envs/agents/trained/{p.parent.name}/{p.name}"
        for p in (REPO / "agents" / "trained").glob("*/*")
        if p.is_file()
    }
    assert len(configs) > 30 and {f"coop_envs/agents/trained/residual_mfid_ppo_fallback/{f}" for f in
                                  ("model.zip", "model_vecnormalize.pkl", "config.yaml")} <= agents
    assert configs <= names and agents <= names, sorted((configs | agents) - names)


def test_numba_cache_falls_back_to_a_temporary_directory(tmp_path: Path) -> None:
    """With neither the package's __pycache__ nor the user cache writable the cache moves to a writable
    temporary directory; with either writable Numba's own locations are kept."""
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    unwritable = blocker / "sub"  # below a regular file: not creatable, even as root
    fallback = fallback_cache_dir([unwritable], unwritable)
    assert fallback is not None and fallback.is_dir() and fallback.name.startswith("coop-envs-numba-cache")
    assert fallback_cache_dir([unwritable], tmp_path) is None
    assert fallback_cache_dir([tmp_path], None) is None


def test_cli_runs_without_home(tmp_path: Path) -> None:
    """`coop-envs --help` and `coop-envs scenarios` work with HOME unset and no writable user cache."""
    env = {"PATH": "/usr/bin:/bin", "PYTHONPATH": ":".join(sys.path)}
    for argv in (["--help"], ["scenarios"]):
        result = subprocess.run([sys.executable, "-m", "coop_envs.cli", *argv], capture_output=True, text=True,
                                env=env, timeout=120, cwd=tmp_path)
        assert result.returncode == 0, result.stderr[-2000:]
