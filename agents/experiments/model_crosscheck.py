"""Print the measured model cross-checks that tests/test_physics.py asserts (1e-9 relative, 1%).

Pinocchio (the controller's model) against MuJoCo (the plant) at 20 random states per arm: max
relative error of M, C qd + g, EE position, Jacobian and J_dot qd; and the wall's static stiffness
(N/m) and damping (N s/m). Run: ``coop-envs experiment model-crosscheck [--arm-model panda|ur5]``; for a URDF
arm also MuJoCo's own compile of the URDF against Pinocchio (M, bias; arm block, fingers at rest).
"""

from __future__ import annotations

import argparse

import mujoco
import numpy as np

from coop_envs.arm_model import ArmModel, scene_arm_models
from coop_envs.env import CoopImpedanceEnv
from coop_envs.physics import wall_force


def relative_error(a: np.ndarray, b: np.ndarray) -> float:
    """max |a - b| / max |b|."""
    return float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-12))


def urdf_import_errors(arm_model: str, rng: np.random.Generator) -> dict[str, float]:
    """Max relative error of M and bias forces: MuJoCo's own URDF compile vs the Pinocchio model."""
    from coop_envs.params import ArmParams
    from coop_envs.robots import mujoco_urdf_text

    m = mujoco.MjModel.from_xml_string(mujoco_urdf_text(arm_model))
    m.opt.gravity[:] = (-9.81, 0.0, 0.0)
    d = mujoco.MjData(m)
    arm = ArmModel(ArmParams(sensor_mass=1e-300), np.zeros(3), np.array([-9.81, 0.0, 0.0]), arm_model)
    nj, full = arm.nj, np.zeros((m.nv, m.nv))
    err = {"M": 0.0, "bias": 0.0}
    for _ in range(20):
        d.qpos[:], d.qvel[:] = 0.0, 0.0
        d.qpos[:nj], d.qvel[:nj] = rng.uniform(-1.5, 1.5, nj), rng.normal(0.0, 1.0, nj)
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, full)
        arm.update(d.qpos[:nj], d.qvel[:nj])
        err["M"] = max(err["M"], relative_error(arm.M, full[:nj, :nj]))
        err["bias"] = max(err["bias"], relative_error(arm.nle, d.qfrc_bias[:nj]))
    return err


def main(argv: list[str] | None = None) -> None:
    """Measure and print."""
    parser = argparse.ArgumentParser(prog="coop-envs experiment model-crosscheck", description=__doc__)
    parser.add_argument("--arm-model", default="philips", choices=("philips", "panda", "ur5"))
    args = parser.parse_args(argv)
    env = CoopImpedanceEnv(arm_model=args.arm_model)
    env.reset(seed=0)
    ph, sc = env.physics, env.scene
    m, d = ph.model, ph.data
    arms = scene_arm_models(sc)
    rng = np.random.default_rng(0)
    err = dict.fromkeys(("M", "bias", "ee_position", "J", "Jdot_qdot"), 0.0)
    full = np.zeros((m.nv, m.nv))
    jac = np.zeros((6, m.nv))
    jac_dot = np.zeros((6, m.nv))
    for _ in range(20):
        d.qpos[ph.arm_qpos] = rng.uniform(-1.5, 1.5, ph.arm_qpos.shape)
        d.qvel[ph.arm_dof] = rng.normal(0.0, 1.0, ph.arm_dof.shape)
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, full)
        for i, arm in enumerate(arms):
            dof, site = ph.arm_dof[i], ph.arm_sites[i]
            v = d.qvel[dof]
            arm.update(d.qpos[ph.arm_qpos[i]], v)
            mujoco.mj_jacSite(m, d, jac[:3], jac[3:], site)
            mujoco.mj_jacDot(m, d, jac_dot[:3], jac_dot[3:], d.site_xpos[site], m.site_bodyid[site])
            for key, ours, theirs in (
                ("M", arm.M, full[np.ix_(dof, dof)]),
                ("bias", arm.nle, d.qfrc_bias[dof]),
                ("ee_position", arm.p, d.site_xpos[site]),
                ("J", arm.J, jac[:, dof]),
                ("Jdot_qdot", arm.Jdot_qdot, jac_dot[:, dof] @ v),
            ):
                err[key] = max(err[key], relative_error(ours, theirs))
    print(f"{args.arm_model}: Pinocchio vs MuJoCo, max relative error:", {k: f"{v:.1e}" for k, v in err.items()})
    if args.arm_model != "philips":
        own = urdf_import_errors(args.arm_model, rng)
        print("Pinocchio vs MuJoCo's own URDF compile, max relative error:", {k: f"{v:.1e}" for k, v in own.items()})
    wall, radius, pen = sc.wall, sc.object.radius, 1e-3
    f0 = wall_force(wall, wall.position - radius + pen, 0.0, radius)
    f1 = wall_force(wall, wall.position - radius + pen, 0.01, radius)
    print(f"wall static stiffness {f0 / pen:.6g} N/m, damping {(f1 - f0) / 0.01:.6g} N s/m")


if __name__ == "__main__":
    main()
