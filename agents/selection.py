"""The do-no-harm selection of :mod:`coop_envs.agents.train`, in the training process or in another one.

:class:`Selection` validates a policy (:class:`coop_envs.agents.evaluate.Validator`), keeps the best
admissible one as ``model.zip`` and writes the curve ``eval.json``. With ``TrainConfig.eval_process``
the training process only snapshots the policy (the model's zip bytes and the pickled VecNormalize
statistics of that moment) and sends it to a spawned worker process that runs the same
:class:`Selection` (:class:`SelectionProcess`): training goes on while the worker validates (on a
free core), and the worker writes ``model.zip`` from the snapshot it validated. Snapshots are
validated in order; the last one (after training) is waited for. Each evaluation is the same
deterministic policy on the same episodes as in-process, so the curve and the selection are the
same (tests/test_residual.py); only the ``eval_time_s`` / ``wall_time_s`` timings differ.
"""

from __future__ import annotations

import io
import json
import multiprocessing
import pickle
import queue
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from coop_envs.agents.evaluate import Act, Validator, policy_act
from coop_envs.agents.residual_env import ResidualEnvConfig

from coop_envs.paths import atomic_path, atomic_write_text

if TYPE_CHECKING:
    from coop_envs.agents.run_config import TrainConfig


class Selection:
    """Validation of candidate policies and the choice of ``model.zip`` (train's module docstring).

    ``envs``: the distinct worker env configs (one per scenario)."""

    def __init__(self, config: TrainConfig, envs: tuple[ResidualEnvConfig, ...], out_dir: Path) -> None:
        self.validator = Validator(envs, config.eval_mismatch, config.eval_episodes, config.harm_tolerance)
        self.out_dir = out_dir
        self.curve: list[dict[str, Any]] = []
        self.best: float | None = None

    def evaluate(self, act: Act, decisions: int, wall_time_s: float, save: Callable[[Path], None]) -> None:
        """Validate ``act`` (the policy after ``decisions`` decisions, ``wall_time_s`` into training);
        ``save(path)`` writes that policy to ``path`` when it is the best admissible one so far."""
        t_eval = time.perf_counter()
        res = self.validator.run(act)
        res |= {"decisions": decisions, "wall_time_s": wall_time_s, "eval_time_s": time.perf_counter() - t_eval}
        if res["admissible"] and (self.best is None or res["score"] > self.best):
            self.best = res["score"]
            save(self.out_dir / "model.zip")
            res["selected"] = True
        self.curve.append(res)
        atomic_write_text(self.out_dir / "eval.json", json.dumps(self.curve, indent=2, allow_nan=True))


def snapshot(model: Any, vn: Any) -> tuple[bytes, bytes | None]:
    """The policy as it is now: the model's zip bytes and the pickled VecNormalize ``vn`` (None: none)."""
    buf = io.BytesIO()
    model.save(buf)
    return buf.getvalue(), pickle.dumps(vn) if vn is not None else None


def _save_snapshot(model_bytes: bytes, vn_bytes: bytes | None, path: Path) -> None:
    """A snapshot as train.save_model writes a model: the statistics beside it first, each atomically."""
    from coop_envs.agents.run_config import vecnormalize_path

    if vn_bytes is not None:
        with atomic_path(vecnormalize_path(path)) as tmp:
            Path(tmp).write_bytes(vn_bytes)
    with atomic_path(path) as tmp:
        Path(tmp).write_bytes(model_bytes)


def _worker(jobs: Any, replies: Any, config: TrainConfig, envs: tuple[ResidualEnvConfig, ...], out_dir: str) -> None:
    """The selection process: builds the :class:`Selection` once, then validates each snapshot job
    (model bytes, VecNormalize bytes, decisions, wall time) until None; then replies "done"."""
    import signal

    import torch
    from coop_envs.agents.run_config import model_class

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # a terminal's Ctrl-C is for the training process (it stops, saves)
    torch.set_num_threads(config.torch_threads)
    selection = Selection(config, envs, Path(out_dir))
    while (job := jobs.get()) is not None:
        model_bytes, vn_bytes, decisions, wall = job
        model = model_class(config).load(io.BytesIO(model_bytes), device="cpu")
        vn = pickle.loads(vn_bytes) if vn_bytes is not None else None
        act, _ = policy_act(model, vn, config.fallback_sigma)
        selection.evaluate(act, decisions, wall,
                           lambda path, m=model_bytes, v=vn_bytes: _save_snapshot(m, v, path))  # type: ignore[misc]
    replies.put("done")


class SelectionProcess:
    """:class:`Selection` in a spawned process (module docstring): :meth:`submit` a snapshot (queued,
    training does not wait), :meth:`close` waits until every submitted one is validated."""

    def __init__(self, config: TrainConfig, envs: tuple[ResidualEnvConfig, ...], out_dir: Path) -> None:
        ctx = multiprocessing.get_context("spawn")
        self._jobs, self._replies = ctx.Queue(), ctx.Queue()
        self._proc = ctx.Process(target=_worker, args=(self._jobs, self._replies, config, envs, str(out_dir)),
                                 daemon=True)
        self._proc.start()

    def _check_alive(self) -> None:
        if not self._proc.is_alive():
            raise RuntimeError(f"validation process: expected it running, got exit code {self._proc.exitcode}")

    def submit(self, model: Any, vn: Any, decisions: int, wall_time_s: float) -> None:
        """Queue the policy as it is now (:func:`snapshot`) for validation."""
        self._check_alive()
        self._jobs.put((*snapshot(model, vn), decisions, wall_time_s))

    def close(self) -> None:
        """Wait for the validation of everything submitted, then end the process."""
        self._jobs.put(None)
        while True:
            try:
                self._replies.get(timeout=5.0)
                break
            except queue.Empty:
                self._check_alive()
        self._proc.join()
