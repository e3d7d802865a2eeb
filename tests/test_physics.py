"""Tests of the physics: Pinocchio arm models against MuJoCo, force/torque sensors against the welds,
a gravity-compensated hold, and the compliant wall's stiffness and damping."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from coop_envs.arm_model import ArmModel
from coop_envs.kinematics import grasp_frames, seed_for, solve_ik
from coop_envs.params import SceneParams, WallParams
from coop_envs.physics import CoopPhysics, wall_force

SCENE = SceneParams()
GRAVITY = np.array(SCENE.gravity)
P0 = np.array([-0.4, 0.0, 0.2])  # the free-motion start of the object centre (m)
IDENTITY_QUAT = np.array([1.0, 0.0, 0.0, 0.0])
RTOL = 1e-9  # Pinocchio vs MuJoCo, relative to the largest entry of the MuJoCo quantity


def _arm_models(scene: SceneParams = SCENE) -> list[ArmModel]:
    """The controller-side Pinocchio model of every arm, from the scene's parameters."""
    return [ArmModel(scene.arm, np.array(b), np.array(scene.gravity)) for b in scene.base_positions]


def _grasp_physics() -> tuple[CoopPhysics, list[ArmModel]]:
    """Physics with the object at P0 and both arms on their grasps by IK (welds unstrained)."""
    physics = CoopPhysics(SCENE, P0, np.eye(3))
    arms = _arm_models()
    frames = grasp_frames(SCENE, P0, np.eye(3))
    q = np.array(
        [solve_ik(a, p, r, seed_for(b)) for a, (p, r), b in zip(arms, frames, SCENE.base_positions, strict=True)]
    )
    physics.set_state(q, P0, IDENTITY_QUAT)
    return physics, arms


def _relative_error(actual: np.ndarray, expected: np.ndarray) -> float:
    """max |actual - expected| / max |expected|."""
    return float(np.abs(actual - expected).max() / np.abs(expected).max())


# --- Pinocchio against MuJoCo ---------------------------------------------------------------------
@pytest.mark.parametrize("arm", [0, 1])
def test_pinocchio_matches_mujoco(arm: int) -> None:
    """M, bias forces, EE pose, Jacobian and J_dot qd agree to 1e-9 at 20 random states per arm."""
    physics = CoopPhysics(SCENE, P0, np.eye(3))
    model, data = physics.model, physics.data
    pin_arm = _arm_models()[arm]
    qpos, dofs, site = physics.arm_qpos[arm], physics.arm_dof[arm], physics.arm_sites[arm]
    full_m = np.zeros((model.nv, model.nv))
    jac = np.zeros((6, model.nv))
    jac_dot = np.zeros((6, model.nv))
    rng = np.random.default_rng(arm)
    worst: dict[str, float] = {}
    for _ in range(20):
        q, v = rng.uniform(-np.pi, np.pi, 6), rng.uniform(-3.0, 3.0, 6)
        data.qpos[qpos], data.qvel[dofs] = q, v
        mujoco.mj_forward(model, data)
        mujoco.mj_fullM(model, data, full_m)
        mujoco.mj_jacSite(model, data, jac[:3], jac[3:], site)
        mujoco.mj_jacDot(model, data, jac_dot[:3], jac_dot[3:], data.site_xpos[site], model.site_bodyid[site])
        pin_arm.update(q, v)
        pairs = {
            "M": (pin_arm.M, full_m[np.ix_(dofs, dofs)]),
            "bias": (pin_arm.nle, data.qfrc_bias[dofs]),
            "position": (pin_arm.p, data.site_xpos[site]),
            "rotation": (pin_arm.R, data.site_xmat[site].reshape(3, 3)),
            "jacobian": (pin_arm.J, jac[:, dofs]),
            "jdot_qdot": (pin_arm.Jdot_qdot, jac_dot[:, dofs] @ v),
        }
        for name, (pin_value, mj_value) in pairs.items():
            worst[name] = max(worst.get(name, 0.0), _relative_error(pin_value, mj_value))
    assert max(worst.values()) < RTOL, worst


# --- sensors, welds and a gravity-compensated hold --------------------------------------------------
def test_sensor_wrench_equals_weld_wrench() -> None:
    """During a hold the F/T sensors read the weld force plus the sensor body's own inertial force."""
    physics, arms = _grasp_physics()
    model, data = physics.model, physics.data
    m_s = SCENE.arm.sensor_mass
    acc = np.zeros(6)
    for k in range(100):
        q, h = physics.arm_q(), physics.ee_wrenches()
        physics.step(np.concatenate([a.gravity(q[i]) + a.jacobian(q[i]).T @ h[i] for i, a in enumerate(arms)]))
        sensed, welded = physics.ee_wrenches(), physics.weld_wrenches()
        if k >= 20:  # after the welds' load-up transient: the difference is about the sensor body's weight
            assert np.abs(sensed - welded).max() < 1.01 * m_s * 9.81
        # Exactly (to 1e-8 N, 1e-5 of the sensor's weight): the sensor body's mass times its acceleration
        # minus g (MuJoCo's object acceleration includes the world's -g); its inertia is negligible, so
        # the moments agree.
        for i, site in enumerate(physics.arm_sites):
            mujoco.mj_objectAcceleration(model, data, mujoco.mjtObj.mjOBJ_SITE, site, acc, 0)
            np.testing.assert_allclose(sensed[i, :3] - welded[i, :3], m_s * acc[3:], rtol=0, atol=1e-8)
            np.testing.assert_allclose(sensed[i, 3:], welded[i, 3:], rtol=0, atol=1e-8)


def test_gravity_compensated_hold() -> None:
    """With tau = g(q) + J^T h from the sensors for 2 s the sensors carry the sphere's weight (1%) and the
    grasps drift by less than 0.1 mm and 1 mrad."""
    physics, arms = _grasp_physics()
    weight = (SCENE.object.mass + SCENE.n_arms * SCENE.arm.sensor_mass) * 9.81  # the sensors weigh too
    drift = np.zeros(2)
    for k in range(2000):
        q, h = physics.arm_q(), physics.ee_wrenches()
        tau = np.concatenate([a.gravity(q[i]) + a.jacobian(q[i]).T @ h[i] for i, a in enumerate(arms)])
        assert not physics.step(tau)
        drift = np.maximum(drift, physics.grasp_drift().max(axis=0))
        if k >= 20:  # after the welds' load-up transient (time constant 2 ms)
            assert physics.ee_wrenches()[:, 0].sum() == pytest.approx(weight, rel=0.01)
    assert drift[0] < 1e-4 and drift[1] < 1e-3, drift


# --- the wall ------------------------------------------------------------------------------------
def test_wall_force_function() -> None:
    """The linear wall: S d + B d_dot while penetrating, nothing otherwise, and it never pulls."""
    wall, r = WallParams(), SCENE.object.radius
    touch = wall.position - r  # object centre z at first contact
    assert wall_force(wall, touch - 1e-3, 0.5, r) == 0.0
    assert wall_force(wall, touch, 0.0, r) == 0.0
    assert wall_force(wall, touch + 1e-3, 0.0, r) == pytest.approx(10.0, rel=1e-12)
    assert wall_force(wall, touch + 1e-3, 0.2, r) == pytest.approx(10.2, rel=1e-12)
    assert wall_force(wall, touch + 1e-4, -10.0, r) == 0.0  # the damper would pull: clipped
    assert wall_force(WallParams(enabled=False), touch + 1e-3, 0.0, r) == 0.0


def test_hunt_crossley_monotone_in_penetration() -> None:
    """The Hunt-Crossley option grows strictly with penetration and starts from zero without a jump."""
    wall, r = WallParams(model="hunt_crossley"), SCENE.object.radius
    touch = wall.position - r
    for z_dot in (0.0, 0.1, -0.1):
        forces = [wall_force(wall, touch + d, z_dot, r) for d in np.linspace(0.0, 5e-3, 51)]
        assert forces[0] == 0.0
        assert np.all(np.diff(forces) > 0.0)


def _wall_step(penetration: float, velocity: np.ndarray) -> tuple[float, np.ndarray]:
    """One physics step of the sphere, freed from its welds, at the given penetration (m) and velocity
    (m/s): the wall's normal force from the sphere's acceleration, and that acceleration minus gravity."""
    physics = CoopPhysics(SCENE, P0, np.eye(3))
    data = physics.data
    data.eq_active[:] = 0
    z = SCENE.wall.position - SCENE.object.radius + penetration
    physics.set_state(None, np.array([P0[0], P0[1], z]), IDENTITY_QUAT)
    data.qvel[physics.object_dof] = np.concatenate([velocity, np.zeros(3)])
    assert not physics.step(np.zeros(6 * SCENE.n_arms))
    acc = (data.qvel[physics.object_dof][:3] - velocity) / SCENE.timestep
    normal = -SCENE.object.mass * acc[2]  # the wall pushes the sphere along -z
    assert data.xfrc_applied[physics.object_body, 2] == pytest.approx(-normal, rel=1e-9)
    return normal, acc - GRAVITY


@pytest.mark.parametrize("penetration", [2e-4, 1e-3, 5e-3])
def test_wall_static_stiffness(penetration: float) -> None:
    """The simulated sphere at rest in the wall feels force/penetration = 1e4 N/m (within 1%)."""
    normal, _ = _wall_step(penetration, np.zeros(3))
    assert normal / penetration == pytest.approx(1e4, rel=0.01)


@pytest.mark.parametrize(("penetration", "z_dot"), [(1e-3, 0.1), (2e-3, -0.05), (5e-4, 0.5)])
def test_wall_damping(penetration: float, z_dot: float) -> None:
    """The simulated sphere moving in the wall feels (F - S d) / z_dot = 1 N s/m (within 1%)."""
    normal, _ = _wall_step(penetration, np.array([0.0, 0.0, z_dot]))
    assert (normal - 1e4 * penetration) / z_dot == pytest.approx(1.0, rel=0.01)


def test_wall_no_force_without_penetration() -> None:
    """Away from the wall, even moving toward it, the sphere only feels gravity."""
    normal, acc = _wall_step(-1e-3, np.array([0.0, 0.0, 0.5]))
    assert normal == 0.0
    np.testing.assert_allclose(acc, 0.0, atol=1e-9)


def test_wall_is_frictionless() -> None:
    """Sliding along the wall while penetrating gives no tangential force."""
    normal, acc = _wall_step(1e-3, np.array([0.3, -0.4, 0.0]))
    assert normal == pytest.approx(10.0, rel=0.01)
    np.testing.assert_allclose(acc[:2], 0.0, atol=1e-9)
