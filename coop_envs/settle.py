"""The fast path of the reset's settle (:meth:`coop_envs.physics.CoopPhysics.settle`), compiled with Numba.

Each iteration of the reference is :meth:`CoopPhysics.hold_static`: mj_forward, the holding torques
tau_i = g_i(q) + J_i^T h_i from MuJoCo's bias forces and grasp-site Jacobians, mj_forward again; then a
position step. Only the commands change between its two mj_forward calls (q and the zero velocity do
not), so the fast path computes the position and velocity stages once (``mj_fwdPosition``,
``mj_fwdVelocity``) and, after the commands, only the actuation, acceleration and constraint stages
(``mj_forwardSkip`` from ``mjSTAGE_VEL``, sensors skipped); the constraint solver's warm start is
``qacc_warmstart``, which neither path writes. Every stage runs on the same inputs as in the reference,
so it gives the same bits; :meth:`CoopPhysics.settle` ends with one full mj_forward (the reference's
closing one, sensors included). The MuJoCo calls go through the engine's addresses
(:mod:`coop_envs.mjcall`), one compiled call before and one after J_i^T h_i, which stays NumPy's
``matmul`` on an array of the reference's layout (the same BLAS gemv call, hence the same bits: a
compiled loop sums in another order). Element-wise operations (the bias gather, + , / gear, max |q_dd|,
the position step) are IEEE-exact in either.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import mujoco
import numpy as np
from numba import njit
from numpy.typing import NDArray

from coop_envs import jit, mjcall
from coop_envs.mjcall import (
    cache_depends_on,
    call_mj_forward_skip,
    call_mj_integrate_pos,
    call_mj_jac_site,
    call_mj_step,
    mj_function_address,
)

if TYPE_CHECKING:
    from coop_envs.physics import CoopPhysics

jit.install_compile_notice()

FUNCTIONS = ("mj_fwdPosition", "mj_fwdVelocity", "mj_jacSite", "mj_forwardSkip", "mj_integratePos")
F_POS, F_VEL, F_JAC, F_SKIP, F_INTEGRATE = range(len(FUNCTIONS))


@njit(cache=True)
def prepare(fn: np.ndarray, m: int, d: int, sites: np.ndarray, dof: np.ndarray, jac: np.ndarray,
            jac_dof_t: np.ndarray, qfrc_bias: np.ndarray, bias: np.ndarray) -> None:
    """Position and velocity stages at the current q, then the hold's inputs: ``jac_dof_t[i]`` = J_i[:, dof_i]^T
    (the grasp site's Jacobian, arm i's columns) and ``bias`` = qfrc_bias[dof] (gravity at zero velocity)."""
    call_mj_step(fn[F_POS], m, d)
    call_mj_step(fn[F_VEL], m, d)
    n, nj = dof.shape
    if nj == 0:
        return
    nv = jac.shape[2]
    for i in range(n):
        jacp = jac[i].ctypes.data
        call_mj_jac_site(fn[F_JAC], m, d, jacp, jacp + 3 * nv * 8, sites[i])
        for j in range(nj):
            bias[i * nj + j] = qfrc_bias[dof[i, j]]
            for r in range(6):
                jac_dof_t[i, j, r] = jac[i, r, dof[i, j]]


@njit(cache=True)
def accelerations(fn: np.ndarray, m: int, d: int, skipstage: int, bias: np.ndarray, prod: np.ndarray,
                  gear: np.ndarray, ctrl: np.ndarray, qacc: np.ndarray) -> float:
    """ctrl = (qfrc_bias + J^T h) / gear, then the actuation, acceleration and constraint stages (sensors
    skipped); max |q_dd| (NaN if any is NaN, as NumPy's max)."""
    for a in range(ctrl.shape[0]):
        ctrl[a] = (bias[a] + prod[a]) / gear[a]
    call_mj_forward_skip(fn[F_SKIP], m, d, skipstage, 1)
    res = 0.0
    for v in range(qacc.shape[0]):
        x = abs(qacc[v])
        if x != x:
            return x
        if x > res:
            res = x
    return res


@njit(cache=True)
def advance(fn: np.ndarray, m: int, d: int, qacc: np.ndarray, qpos: np.ndarray, qvel: np.ndarray,
            step: np.ndarray, h: float, more: bool, sites: np.ndarray, dof: np.ndarray, jac: np.ndarray,
            jac_dof_t: np.ndarray, qfrc_bias: np.ndarray, bias: np.ndarray) -> None:
    """The settle's position step from rest, q <- q (+) h^2 q_dd (mj_integratePos of h q_dd over h) and
    qvel = 0; with ``more`` then the next iteration's :func:`prepare`."""
    for v in range(qacc.shape[0]):
        step[v] = qacc[v] * h
    call_mj_integrate_pos(fn[F_INTEGRATE], m, qpos.ctypes.data, step.ctypes.data, h)
    qvel[:] = 0.0
    if more:
        prepare(fn, m, d, sites, dof, jac, jac_dof_t, qfrc_bias, bias)


for _fn in (prepare, accelerations, advance):
    cache_depends_on(_fn, mjcall)


class CompiledHold:
    """The fast path's buffers and MjData/MjModel views for one :class:`CoopPhysics` (MuJoCo's arrays never
    move; set_scene and the plant's motor gains write into them in place). Build with :meth:`of`."""

    def __init__(self, ph: CoopPhysics, fn: np.ndarray) -> None:
        m, d = ph.model, ph.data
        n, nj = ph.arm_dof.shape
        self.fn, self.m, self.d = fn, m._address, d._address
        self.skipstage = int(mujoco.mjtStage.mjSTAGE_VEL)
        self.sites = np.ascontiguousarray(ph.arm_sites, dtype=np.int64)
        self.dof = np.ascontiguousarray(ph.arm_dof, dtype=np.int64)
        self.jac = np.zeros((n, 6, m.nv))
        # J_i[:, dof_i]^T C-contiguous (nj, 6): the layout of hold_static's jac[:, dof].T, so that
        # np.matmul(jac_dof_t[i], h_i) is the same BLAS call as its jac[:, dof].T @ wrenches[i]
        self.jac_dof_t = np.zeros((n, nj, 6))
        self.bias = np.zeros(n * nj)
        self.prod = np.zeros((n, nj))
        self.prod_flat = self.prod.reshape(-1)
        self.step = np.zeros(m.nv)
        self.qfrc_bias, self.ctrl, self.gear = d.qfrc_bias, d.ctrl, m.actuator_gear[:, 0]
        self.qacc, self.qpos, self.qvel = d.qacc, d.qpos, d.qvel
        self.products: list[tuple[NDArray[np.float64], ...]] = []  # (J_i[:, dof_i]^T, h_i, out) per arm

    @classmethod
    def of(cls, ph: CoopPhysics) -> CompiledHold | None:
        """The fast path of ``ph``, or None where MuJoCo cannot be called from compiled code
        (:func:`coop_envs.mjcall.mj_step_address`; the settle then takes its reference path)."""
        addresses = [mj_function_address(name) for name in FUNCTIONS]
        if any(a is None for a in addresses):
            return None
        return cls(ph, np.array(addresses, dtype=np.int64))

    def start(self, wrenches: NDArray[np.float64]) -> None:
        """A settle holding ``wrenches`` (n, 6) begins: the first iteration's position and velocity stages."""
        n, nj = self.dof.shape
        self.products = [(self.jac_dof_t[i], wrenches[i], self.prod[i]) for i in range(n)] if nj else []
        prepare(self.fn, self.m, self.d, self.sites, self.dof, self.jac, self.jac_dof_t, self.qfrc_bias, self.bias)

    def accelerations(self) -> float:
        """The holding commands at the current q and the accelerations under them: max |q_dd|."""
        for jac_dof_t, h, out in self.products:
            np.matmul(jac_dof_t, h, out=out)
        return float(accelerations(self.fn, self.m, self.d, self.skipstage, self.bias, self.prod_flat, self.gear,
                                   self.ctrl, self.qacc))

    def advance(self, h: float, more: bool) -> None:
        """The position step of pseudo-step ``h``; with ``more`` the next iteration's stages after it."""
        advance(self.fn, self.m, self.d, self.qacc, self.qpos, self.qvel, self.step, h, more, self.sites, self.dof,
                self.jac, self.jac_dof_t, self.qfrc_bias, self.bias)
