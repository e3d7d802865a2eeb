"""The log-map orientation error of the robust cascade (CascadeConfig.orientation_error = "log") against an
independent computation: SciPy's rotation vectors and central finite differences along random motions,
at angles up to just below pi (the thesis's sin(theta) axis form is valid only below pi/2)."""

from __future__ import annotations

import numpy as np
import pytest
from coop_envs.baselines import kernel
from scipy.spatial.transform import Rotation


def _t(m: np.ndarray) -> tuple:
    return tuple(np.asarray(m, dtype=float).ravel())


def _arr(x: tuple) -> np.ndarray:
    return np.array(x).reshape(3, 3) if len(x) == 9 else np.array(x)


def _log(ra: np.ndarray, rb: np.ndarray) -> np.ndarray:
    """theta axis of R_b R_a^T (SciPy)."""
    return Rotation.from_matrix(rb @ ra.T).as_rotvec()


def _pair(rng: np.random.Generator, angle: float) -> tuple[np.ndarray, np.ndarray]:
    ra = Rotation.random(random_state=rng.integers(1 << 30)).as_matrix()
    axis = rng.normal(size=3)
    return ra, Rotation.from_rotvec(angle * axis / np.linalg.norm(axis)).as_matrix() @ ra


@pytest.mark.parametrize("angle", [0.0, 1e-7, 0.03, 0.5, 1.2, np.pi / 2, 2.0, 2.8, np.pi - 1e-3])
def test_log_error_matches_scipy(angle: float) -> None:
    rng = np.random.default_rng(int(angle * 1000))
    for _ in range(10):
        ra, rb = _pair(rng, angle)
        e = _arr(kernel.log_error3(_t(ra), _t(rb)))
        np.testing.assert_allclose(e, _log(ra, rb), atol=1e-9)
        assert abs(np.linalg.norm(e) - angle) < 1e-9


@pytest.mark.parametrize("angle", [0.0, 0.02, 0.7, 1.6, 2.3, 3.0])
def test_log_rates_match_finite_differences(angle: float) -> None:
    """d/dt e = L^T w_b - L w_a and d/dt L (orientation_terms) against central differences of SciPy's
    rotation vector along R_a(t) = exp(t w_a) R_a, R_b(t) = exp(t w_b) R_b."""
    rng = np.random.default_rng(7 + int(10 * angle))
    h = 1e-6
    for _ in range(10):
        ra, rb = _pair(rng, angle)
        wa, wb = rng.normal(size=3), rng.normal(size=3)

        def at(t: float, ra: np.ndarray = ra, rb: np.ndarray = rb, wa: np.ndarray = wa,
               wb: np.ndarray = wb) -> tuple[np.ndarray, np.ndarray]:
            return (Rotation.from_rotvec(t * wa).as_matrix() @ ra, Rotation.from_rotvec(t * wb).as_matrix() @ rb)

        _, lm, ld, ed = (_arr(x) for x in kernel.orientation_terms(True, _t(ra), _t(rb), _t(wa), _t(wb)))
        (ra_p, rb_p), (ra_m, rb_m) = at(h), at(-h)
        ed_fd = (_log(ra_p, rb_p) - _log(ra_m, rb_m)) / (2 * h)
        np.testing.assert_allclose(ed, ed_fd, atol=2e-6)
        np.testing.assert_allclose(ed, lm.T @ wb - lm @ wa, atol=1e-12)
        l_p = _arr(kernel.log_jacobian3(_t(_log(ra_p, rb_p))))
        l_m = _arr(kernel.log_jacobian3(_t(_log(ra_m, rb_m))))
        np.testing.assert_allclose(ld, (l_p - l_m) / (2 * h), atol=2e-5)


def test_thesis_form_is_sin_theta_axis_and_log_agrees_below() -> None:
    """The thesis-literal option keeps T3.13 (|e| = sin theta, which falls again beyond pi/2); the log map's
    |e| = theta, and both agree to second order at small angles."""
    rng = np.random.default_rng(11)
    for angle in (0.01, 1.0, 2.5):
        ra, rb = _pair(rng, angle)
        e_th = _arr(kernel.orientation_error3(_t(ra), _t(rb)))
        e_log = _arr(kernel.log_error3(_t(ra), _t(rb)))
        assert abs(np.linalg.norm(e_th) - np.sin(angle)) < 1e-12
        np.testing.assert_allclose(e_th, np.sin(angle) / angle * e_log, atol=1e-12)
