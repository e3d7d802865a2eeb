"""Shared test helpers (pytest fixtures)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

Steps = list[tuple[Any, ...]]


def _assert_same_steps(a: Steps, b: Steps) -> None:
    """Step results (obs, reward, terminated, truncated, info) of two paths: float32 observations,
    rewards and flags bit-identical; info: same keys, reward terms, strings, tuples and the plant exactly,
    recorded trace rewards exactly, every other value (same type) to 1e-12."""
    assert len(a) == len(b)
    for (o1, r1, te1, tr1, i1), (o2, r2, te2, tr2, i2) in zip(a, b, strict=True):
        assert o1.dtype == o2.dtype == np.float32
        assert np.array_equal(o1, o2, equal_nan=True)
        assert (r1 == r2 or (np.isnan(r1) and np.isnan(r2))) and te1 == te2 and tr1 == tr2
        assert i1.keys() == i2.keys()
        for key, v in i1.items():
            w = i2[key]
            if key == "reward_terms":
                assert v.keys() == w.keys()
                np.testing.assert_array_equal(list(v.values()), list(w.values()))
            elif key == "plant" or isinstance(v, str | tuple):  # plant, termination_reason, mujoco_warnings
                assert v == w, key
            elif key in ("internal_wrench_definitions", "trace"):
                assert v.keys() == w.keys(), key
                for name, series in v.items():
                    np.testing.assert_allclose(series, w[name], rtol=0, atol=1e-12, err_msg=f"{key} {name}")
                if key == "trace":
                    np.testing.assert_array_equal(v["reward"], w["reward"])
            else:
                assert type(v) is type(w), key
                np.testing.assert_allclose(v, w, rtol=0, atol=1e-12, err_msg=key)


@pytest.fixture
def assert_same_steps() -> Callable[[Steps, Steps], None]:
    """The comparison of two paths' step results (see :func:`_assert_same_steps`)."""
    return _assert_same_steps


@pytest.fixture(scope="session")
def short_wall_scenario(tmp_path_factory: pytest.TempPathFactory) -> str:
    """A scenario YAML path: wall_all_loops cut to 0.7 s (contact commanded from 0.5 s: 0.2 s of
    contact, the settling window of evaluate), for short evaluate / oracle episodes."""
    from coop_envs.config import CONFIG_ROOT

    text = (CONFIG_ROOT / "scenarios" / "wall_all_loops.yaml").read_text()
    text = text.replace("name: wall_all_loops", "name: wall_short").replace("duration: 1.5", "duration: 0.7")
    path = tmp_path_factory.mktemp("scenario") / "wall_short.yaml"
    path.write_text(text)
    return str(path)
