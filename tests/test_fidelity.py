"""Controller and simulation fidelity (issue 10): internal impedance in the hand's frame, the
measured-force forms of the object impedance, and their mechanisms."""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from coop_envs.baselines.config import load_controller_config
from coop_envs.baselines.evaluate import Rollout
from coop_envs.baselines.experiments import (
    THESIS_SCENARIOS,
    Case,
    dominant_frequency,
    eigen_band,
    nyquist_amplitude,
    run,
)

from coop_envs.config import from_dict
from coop_envs.env import CoopImpedanceEnv
from coop_envs.errors import ConfigError
from coop_envs.params import load_scene
from coop_envs.reference_demand import reference_demand
from coop_envs.scenarios import ScenarioConfig, load_scenario

SETTLED = slice(-500, None)  # last 0.5 s at 1 kHz


def _long(seconds: float) -> Callable[[ScenarioConfig], ScenarioConfig]:
    """A scenario edit that sets the episode length (s)."""
    return lambda sc: dataclasses.replace(sc, duration=seconds)


@functools.cache
def _run(case: Case) -> tuple[dict[str, Any], Rollout, np.ndarray]:
    """run(case), cached across the tests of this module."""
    return run(case)


def test_internal_defaults_hand_frame_no_filter() -> None:
    """Every shipped controller uses the hand-frame internal impedance without the low-pass."""
    for name in ("motion_internal", "all_loops", "motion_internal_gains_x10", "motion_internal_stiff"):
        cfg = load_controller_config(name)
        assert cfg.internal.frame == "hand" and cfg.internal.filter_hz == 0.0, name


def test_internal_frame_rejects_unknown() -> None:
    """internal.frame is one of hand / world / retune; anything else is rejected naming it."""
    from coop_envs.baselines.config import CascadeConfig

    with pytest.raises(ConfigError, match="frame"):
        from_dict(CascadeConfig, {"internal": {"frame": "tool"}}, "controller")


def test_free_motion_internal_stable_without_filter() -> None:
    """free_motion_internal, no filter: hand frame and online re-tuning stay small and free of the
    period-2 oscillation."""
    for frame in ("hand", "retune"):
        m, r, _ = _run(Case("free_motion_internal", internal=(("frame", frame), ("filter_hz", 0.0))))
        assert not m["terminated"], frame
        assert m["internal_force_peak"] < 0.02, (frame, m["internal_force_peak"])
        assert nyquist_amplitude(r.internal_wrench[SETTLED, 1]) < 1e-4, frame


def test_world_frozen_internal_impedance_oscillates_at_nyquist() -> None:
    """The thesis-literal world-frozen impedance without filter breaks into a period-2 (500 Hz at
    1 ms) oscillation; the 100 Hz filter masks it."""
    m, r, _ = _run(Case("free_motion_internal", internal=(("frame", "world"), ("filter_hz", 0.0))))
    fy = r.internal_wrench[:, 1]
    assert m["internal_force_peak"] > 1.0
    assert nyquist_amplitude(fy[SETTLED]) > 1.0
    assert dominant_frequency(fy[SETTLED], 1e-3) == pytest.approx(500.0, abs=5.0)
    m, _, _ = _run(Case("free_motion_internal", internal=(("frame", "world"), ("filter_hz", 100.0))))
    assert m["internal_force_peak"] < 0.02


def test_internal_impedance_eigen_band_every_scenario() -> None:
    """eig(Lambda_i(q) D_i^-1) stays in [0.6, 1.5] along every thesis scenario's motion for the
    hand-frame D_i; the world-frozen D_i leaves it (up to > 5) under the 0.2 rad rotation."""
    scene = load_scene()
    env = CoopImpedanceEnv()
    for name in THESIS_SCENARIOS:
        q = reference_demand(scene, load_scenario(name), dt=0.02).q
        lo, hi = eigen_band(q, "hand", env)
        assert 0.6 <= lo <= hi <= 1.5, (name, lo, hi)
        if name.startswith("free_motion"):
            assert eigen_band(q, "world", env)[1] > 5.0, name


def test_measured_force_form_limit_cycle() -> None:
    """Form "measured" (positive force feedback, gain S_env/S_o ~ 0.99) never settles: a ~11 Hz limit
    cycle that loses contact (0 N) every few cycles and overshoots 5 N by > 20%."""
    m, r, _ = _run(Case("wall_all_loops", "all_loops_measured", scenario_edit=_long(3.0)))
    f, t = r.contact_force[:, 2], r.time
    late = f[t > 1.0]
    assert np.isnan(m["contact_force_settling_time"])
    assert late.min() == 0.0 and late.max() > 6.0
    assert 5.0 < dominant_frequency(late, 1e-3) < 20.0


def test_corrected_form_settles_exactly() -> None:
    """Form "corrected" (model form + bounded integral of the measured error, negative feedback)
    settles and removes the model form's steady-state contact-force error."""
    mc, rc, _ = _run(Case("wall_all_loops", "all_loops", object=(("form", "corrected"),), scenario_edit=_long(3.0)))
    mm, _, _ = _run(Case("wall_all_loops", "all_loops", scenario_edit=_long(3.0)))
    assert not np.isnan(mc["contact_force_settling_time"])
    assert mc["contact_force_steady_state_error"] < 0.25 * mm["contact_force_steady_state_error"]
    assert rc.contact_force[rc.time > 1.0, 2].min() > 4.0  # never loses contact
