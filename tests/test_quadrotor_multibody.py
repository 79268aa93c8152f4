"""Cross-check ``QuadrotorPlant`` against an independent model: a Drake ``MultibodyPlant`` with
one free rigid body of the same mass and inertia, driven by rotor forces applied at the rotor
positions through the ``applied_spatial_force`` input port."""

import dataclasses

import numpy as np
import pytest
from pydrake.autodiffutils import AutoDiffXd
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.math import SpatialForce, SpatialVelocity
from pydrake.multibody.plant import ExternallyAppliedSpatialForce, MultibodyPlant
from pydrake.multibody.tree import RotationalInertia, SpatialInertia

from tcbf_drake.quadrotor import QuadrotorPlant, QuadrotorState, load_vehicle
from tcbf_drake.quadrotor import state as qs
from tcbf_drake.quadrotor.params import QuadrotorParams


def make_mbp(params: QuadrotorParams):
    mbp = MultibodyPlant(time_step=0.0)
    J = params.J
    I_BBcm_B = RotationalInertia(J[0, 0], J[1, 1], J[2, 2], J[0, 1], J[0, 2], J[1, 2])
    M_BBcm_B = SpatialInertia.MakeFromCentralInertia(params.mass, np.zeros(3), I_BBcm_B)
    body = mbp.AddRigidBody("quadrotor", M_BBcm_B)
    mbp.mutable_gravity_field().set_gravity_vector([0.0, 0.0, -params.gravity])
    mbp.Finalize()
    return mbp, body


def rotor_forces(params, body, R_WB, w2, dist):
    """Rotor thrusts k_F ω_i² along body z at the rotor positions, yaw reactions ∓k_M ω_i²
    about body z, and the disturbance (F_W at the CoM, τ_B), all as world-frame spatial
    forces applied at body-fixed points."""
    l, kf, km = params.arm_length, params.k_f, params.k_m
    positions = [[l, 0, 0], [0, l, 0], [-l, 0, 0], [0, -l, 0]]
    yaw_sign = [-1.0, 1.0, -1.0, 1.0]
    z_W = R_WB[:, 2]
    out = []
    for i in range(4):
        f = ExternallyAppliedSpatialForce()
        f.body_index = body.index()
        f.p_BoBq_B = np.array(positions[i], dtype=float)
        f.F_Bq_W = SpatialForce(tau=yaw_sign[i] * km * w2[i] * z_W, f=kf * w2[i] * z_W)
        out.append(f)
    d = ExternallyAppliedSpatialForce()
    d.body_index = body.index()
    d.p_BoBq_B = np.zeros(3)
    d.F_Bq_W = SpatialForce(tau=R_WB @ dist[3:], f=dist[:3])
    out.append(d)
    return out


def quat_to_R(q):
    """R(q) for a unit quaternion (w, x, y, z); works for AutoDiffXd entries."""
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def mbp_state_derivative(mbp, body, ctx, params, x, w2, dist):
    """ẋ2 in the layout of ``QuadrotorPlant`` computed from the MultibodyPlant."""
    R_WB = x[qs.R].reshape(3, 3)
    Omega_B = x[qs.W]
    mbp.SetFreeBodyPose(ctx, body, RigidTransform(RotationMatrix(R_WB), x[qs.P]))
    # MBP free-body velocity: w_WB and v_WBo, both expressed in W.
    mbp.SetFreeBodySpatialVelocity(ctx, body, SpatialVelocity(w=R_WB @ Omega_B, v=x[qs.V]))
    mbp.get_applied_spatial_force_input_port().FixValue(
        ctx, rotor_forces(params, body, R_WB, w2, dist)
    )
    A_WB = mbp.EvalBodySpatialAccelerationInWorld(ctx, body)
    # Also via the generalized accelerations, which for a free body are (α_W, a_W).
    vdot = mbp.EvalTimeDerivatives(ctx).get_generalized_velocity().CopyToVector()
    np.testing.assert_allclose(
        vdot, np.concatenate([A_WB.rotational(), A_WB.translational()]), rtol=1e-13, atol=1e-12
    )
    # Ω_B = Rᵀ w_W  ⇒  Ω̇_B = Ṙᵀ w_W + Rᵀ α_W = −[Ω]∧ Rᵀ w_W + Rᵀ α_W = −Ω × Ω + Rᵀ α_W = Rᵀ α_W.
    Omega_dot_B = R_WB.T @ A_WB.rotational()
    # Ṙ from the MBP's quaternion rate: differentiate R(q) along q̇ with AutoDiffXd.
    # Free-body coordinates: q = (qw, qx, qy, qz, p_WBo), v = (w_WB_W, v_WBo_W).
    q, v = mbp.GetPositions(ctx), mbp.GetVelocities(ctx)
    qdot = mbp.MapVelocityToQDot(ctx, v)
    quat, quat_dot = q[:4], qdot[:4]
    R_ad = quat_to_R([AutoDiffXd(quat[k], [quat_dot[k]]) for k in range(4)])
    Rdot = np.array([[R_ad[i, j].derivatives()[0] for j in range(3)] for i in range(3)])
    np.testing.assert_allclose(np.array([[e.value() for e in r] for r in R_ad]), R_WB, atol=1e-12)
    pdot = qdot[4:7]
    np.testing.assert_allclose(v[3:], x[qs.V], atol=1e-14)
    return np.concatenate([pdot, A_WB.translational(), Rdot.reshape(9), Omega_dot_B])


def random_rotation(rng) -> np.ndarray:
    q = rng.normal(size=4)
    return quat_to_R(q / np.linalg.norm(q))


def off_diagonal_vehicle(params):
    """Same vehicle with a full (non-diagonal) SPD inertia, to exercise the Ω × JΩ term."""
    J = params.J + np.array([[0.0, 2e-4, -1e-4], [2e-4, 0.0, 3e-4], [-1e-4, 3e-4, 0.0]])
    assert np.linalg.eigvalsh(J).min() > 0
    return dataclasses.replace(params, inertia=J.tolist())


@pytest.mark.parametrize("vehicle", ["hummingbird", "full_inertia"])
def test_matches_multibody_plant(vehicle):
    params = load_vehicle()
    if vehicle == "full_inertia":
        params = off_diagonal_vehicle(params)
    plant = QuadrotorPlant(params)
    mbp, body = make_mbp(params)
    mbp_ctx = mbp.CreateDefaultContext()
    ctx = plant.CreateDefaultContext()
    rng = np.random.default_rng(42)
    worst = 0.0
    for k in range(20):
        x = QuadrotorState.pack(
            rng.normal(size=3),
            rng.normal(scale=2.0, size=3),
            random_rotation(rng),
            rng.normal(scale=4.0, size=3),
        )
        w2 = rng.uniform(0.0, 1.0, 4) * params.omega2_max
        dist = (
            np.zeros(6)
            if k < 10
            else np.concatenate([rng.normal(scale=2.0, size=3), rng.normal(scale=0.05, size=3)])
        )
        ctx.SetContinuousState(x)
        plant.get_rotor_speeds_squared_input_port().FixValue(ctx, w2)
        if k >= 10:
            plant.get_disturbance_input_port().FixValue(ctx, dist)
        xd = plant.EvalTimeDerivatives(ctx).CopyToVector()
        xd_mbp = mbp_state_derivative(mbp, body, mbp_ctx, params, x, w2, dist)
        # p̈ (world), Ṙ, Ω̇ (body) and ṗ: all to 1e-9 absolute.
        np.testing.assert_allclose(xd[qs.P], xd_mbp[qs.P], rtol=0, atol=1e-9)
        np.testing.assert_allclose(xd[qs.V], xd_mbp[qs.V], rtol=0, atol=1e-9)
        np.testing.assert_allclose(xd[qs.R], xd_mbp[qs.R], rtol=0, atol=1e-9)
        np.testing.assert_allclose(xd[qs.W], xd_mbp[qs.W], rtol=0, atol=1e-9)
        worst = max(worst, np.abs(xd - xd_mbp).max())
    print(f"{vehicle}: max |ẋ_plant − ẋ_MBP| over 20 states = {worst:.2e}")
