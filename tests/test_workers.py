"""Envs in other processes and copies: fresh worker processes (spawn) find the env ids through the
``coop_envs:`` form, a deepcopy'd env reuses the compiled code, the first compile is announced from
Python, and an unreachable Ray cluster is one line."""

from __future__ import annotations

import copy
import os
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from coop_envs import core
from coop_envs.cli import main

SPAWN_WORKERS = """
import sys
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import SubprocVecEnv

if __name__ == "__main__":
    assert "coop_envs" not in sys.modules  # the parent never imports the package either
    for env_id, n_envs in zip(sys.argv[1::2], sys.argv[2::2]):
        try:
            venv = make_vec_env(env_id, n_envs=int(n_envs), seed=0, vec_env_cls=SubprocVecEnv,
                                vec_env_kwargs={"start_method": "spawn"})
        except Exception as exc:  # a worker that cannot make the env dies; the parent sees its pipe close
            print("failed", type(exc).__name__)
            continue
        venv.reset()
        obs, reward, done, info = venv.step([venv.action_space.sample() * 0 for _ in range(venv.num_envs)])
        print(obs.shape, bool(abs(obs).max() > 0))
        venv.close()
"""


def test_spawned_subproc_workers_need_the_module_qualified_id(tmp_path: Path) -> None:
    """SB3 SubprocVecEnv workers started with spawn, in a program that never imports coop_envs, make and
    step "coop_envs:CoopImpedanceResidual-v1" (Gymnasium imports the module before looking the id up).
    The bare id fails there: Gymnasium 1.x loads no plugins (the cause the docs give for the form)."""
    size = gym.make("CoopImpedanceResidual-v1").observation_space.shape[0]
    script = tmp_path / "spawn_workers.py"
    script.write_text(SPAWN_WORKERS)
    out = subprocess.run([sys.executable, str(script), "CoopImpedance-v1", "1", "coop_envs:CoopImpedanceResidual-v1",
                          "2"], capture_output=True, text=True, timeout=900, cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-3000:]
    bare, qualified = out.stdout.strip().splitlines()[-2:]
    assert bare.startswith("failed"), bare
    assert qualified == f"(2, {size}) True", qualified


def _signatures() -> dict[str, int]:
    return {name: len(fn.signatures) for name, fn in vars(core).items() if hasattr(fn, "signatures")}


@pytest.mark.parametrize("env_id", ["CoopImpedance-v1", "CoopImpedanceResidual-v1"])
def test_deepcopied_env_steps_with_the_compiled_specialisations(env_id: str) -> None:
    """A deepcopy'd env (mid-episode, stepped without a reset) calls the compiled core with the argument
    types of the original: no new Numba specialisation (the reference table stays read-only), and the
    copy continues the episode exactly as the original does."""
    env = gym.make(env_id)
    env.reset(seed=0)
    zero = np.zeros(env.action_space.shape, np.float32)
    env.step(zero)
    before = _signatures()
    twin = copy.deepcopy(env)
    a = twin.step(zero)[0]
    b = env.step(zero)[0]
    assert _signatures() == before
    np.testing.assert_array_equal(a, b)


def test_first_compile_is_announced_from_python(tmp_path: Path) -> None:
    """From Python (no CLI), the first compile of the package's code logs one warning naming what
    compiles; a second process with the warm cache says nothing."""
    code = "from coop_envs import core\nassert core.norm3(3.0, 4.0, 0.0) == 5.0\n"
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba-cache")}
    cold, warm = (subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
                  for _ in range(2))
    assert cold.stderr.count("compiling the controller and env core with Numba") == 1, cold.stderr
    assert "coop_envs.core.norm3" in cold.stderr
    assert "compiling" not in warm.stderr, warm.stderr


@pytest.mark.parametrize("address, message", [
    ("ray://127.0.0.1:1", "expected a reachable Ray cluster, got 'ray://127.0.0.1:1'"),
    ("127.0.0.1:1", "expected a reachable Ray cluster"),
    ("not-an-address", "expected auto, ray://HOST:PORT or HOST:PORT"),
])
def test_unreachable_ray_address_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str], address: str,
                                             message: str) -> None:
    """`coop-envs sweep --address` to no cluster: one `coop-envs sweep: error:` line, exit 2, within the
    connect timeout, nothing written into --out."""
    pytest.importorskip("ray")
    out = tmp_path / "sweep"
    t0 = time.perf_counter()
    assert main(["sweep", "--config", "smoke", "--address", address, "--out", str(out)]) == 2
    assert time.perf_counter() - t0 < 15.0
    err = capsys.readouterr().err.strip()
    assert err.startswith("coop-envs sweep: error: --address: ") and message in err and len(err.splitlines()) == 1
    assert not out.exists() or not any(out.iterdir())  # checked writable by the CLI, nothing written
