"""``QuadrotorPlant`` (Σ2 of Sec. 4) and its SceneGraph geometry."""

from __future__ import annotations

import itertools

import numpy as np
from pydrake.common.value import Value
from pydrake.geometry import FramePoseVector, SceneGraph
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import BasicVector, BasicVector_, Diagram, LeafSystem, LeafSystem_
from pydrake.systems.scalar_conversion import TemplateSystem

from tcbf_drake import kernels
from tcbf_drake.quadrotor import state as qs
from tcbf_drake.quadrotor.params import QuadrotorParams, load_vehicle, mixer_matrix
from tcbf_drake.resources import ConfigureParser

VISUAL_MODEL_URL = "package://tcbf_drake/vehicles/quadrotor.urdf"
DEFAULT_PROJECTION_PERIOD = 0.01  # [s] period of the SO(3) re-projection event


def quadrotor_dynamics(x, f, M, params: QuadrotorParams, force_W=None, torque_B=None):
    """``ẋ2`` of Sec. 4 for thrust ``f`` [N] and body moment ``M`` [N m] (any scalar type).

    ``ṗ = v``, ``v̇ = −g e3 + (f/m) R e3 (+ F_ext/m)``, ``Ṙ = R [Ω]∧``,
    ``Ω̇ = J⁻¹(M (+ τ_ext) − Ω × JΩ)``. ``force_W`` is a world-frame force [N] and
    ``torque_B`` a body-frame torque [N m], both optional.
    """
    x = np.asarray(x).reshape(-1)
    v, Rm, w = x[qs.V], x[qs.R].reshape(3, 3), x[qs.W]
    m, g, J = params.mass, params.gravity, params.J
    acc = Rm[:, 2] * (f / m) - np.array([0.0, 0.0, g])
    if force_W is not None:
        acc = acc + np.asarray(force_W) / m
    moment = np.asarray(M)
    if torque_B is not None:
        moment = moment + np.asarray(torque_B)
    Rdot = Rm @ qs.hat(w)
    wdot = np.linalg.solve(J, np.eye(3)) @ (moment - np.cross(w, J @ w))
    return np.concatenate([v, acc, Rdot.reshape(9), wdot])


def _quadrotor_dynamics_float(x, f, M, m, g, Jinv, J, fx, fy, fz, tx, ty, tz):
    """Scalar-math twin of :func:`quadrotor_dynamics` for ``float`` (no small-array numpy)."""
    (_, _, _, vx, vy, vz, r00, r01, r02, r10, r11, r12, r20, r21, r22, wx, wy, wz) = x
    fm = f / m
    ax, ay, az = r02 * fm + fx / m, r12 * fm + fy / m, r22 * fm - g + fz / m
    # R [w]^
    d00, d01, d02 = r01 * wz - r02 * wy, r02 * wx - r00 * wz, r00 * wy - r01 * wx
    d10, d11, d12 = r11 * wz - r12 * wy, r12 * wx - r10 * wz, r10 * wy - r11 * wx
    d20, d21, d22 = r21 * wz - r22 * wy, r22 * wx - r20 * wz, r20 * wy - r21 * wx
    (j00, j01, j02), (j10, j11, j12), (j20, j21, j22) = J
    hx, hy, hz = (
        j00 * wx + j01 * wy + j02 * wz,
        j10 * wx + j11 * wy + j12 * wz,
        j20 * wx + j21 * wy + j22 * wz,
    )
    mx = M[0] + tx - (wy * hz - wz * hy)
    my = M[1] + ty - (wz * hx - wx * hz)
    mz = M[2] + tz - (wx * hy - wy * hx)
    (i00, i01, i02), (i10, i11, i12), (i20, i21, i22) = Jinv
    return [
        vx,
        vy,
        vz,
        ax,
        ay,
        az,
        d00,
        d01,
        d02,
        d10,
        d11,
        d12,
        d20,
        d21,
        d22,
        i00 * mx + i01 * my + i02 * mz,
        i10 * mx + i11 * my + i12 * mz,
        i20 * mx + i21 * my + i22 * mz,
    ]


@TemplateSystem.define("QuadrotorPlant_")
def QuadrotorPlant_(T):
    class Impl(LeafSystem_[T]):
        """Rigid-body quadrotor on SO(3) driven by squared rotor speeds (Sec. 4).

        .. pydrake_system::

            name: QuadrotorPlant
            input_ports:
            - rotor_speeds_squared
            - disturbance (optional)
            output_ports:
            - state
            - X_WB

        * ``rotor_speeds_squared`` (4): ω_i² [(rad/s)²], turned into ``(f, M)`` by the mixer
          matrix of Sec. 4.3 (:func:`mixer_matrix`); not clipped here (see ``RotorMixer``).
        * ``disturbance`` (6, optional): ``(F_W [N], τ_B [N m])``, a world-frame force and a
          body-frame torque; zero when disconnected.
        * ``state`` (18): ``x2 = (p, v, R, Ω)``, layout in :mod:`tcbf_drake.quadrotor.state`.
        * ``X_WB`` (abstract ``RigidTransform``, ``float`` only): the body pose, for geometry.

        Staying on SO(3): for ``float`` the plant declares a periodic unrestricted-update
        event (period ``projection_period``, default 10 ms) that replaces ``R`` by its nearest
        rotation (SVD). This is the documented remedy for integrator drift; the derivative
        itself is exactly Sec. 4 so ``Linearize`` and autodiff see the paper's model.
        Scalar-converted copies (AutoDiffXd, Expression) have no such event.

        Args:
            params: vehicle parameters (default: the shipped Hummingbird file).
            projection_period: [s] SO(3) projection period; ``0`` disables it.
        """

        def _construct(
            self,
            params: QuadrotorParams | None = None,
            projection_period: float = DEFAULT_PROJECTION_PERIOD,
            converter=None,
        ):
            LeafSystem_[T].__init__(self, converter)
            self.params = params if params is not None else load_vehicle()
            self.projection_period = float(projection_period)
            self._mix = mixer_matrix(self.params)
            self._J = self.params.J
            self._Jinv = np.linalg.inv(self._J)
            self._Jt = tuple(tuple(r) for r in self._J.tolist())
            self._Jinvt = tuple(tuple(r) for r in self._Jinv.tolist())
            self._zero_wrench, self._xdot = np.zeros(6), np.empty(qs.NUM_STATES)
            self._u_port = self.DeclareVectorInputPort("rotor_speeds_squared", 4)
            self._d_port = self.DeclareVectorInputPort("disturbance", 6)
            # default state: hover at the origin (R = I), so default contexts are on SO(3)
            self.DeclareContinuousState(BasicVector_[T](qs.QuadrotorState.hover().tolist()))
            self._state_port = self.DeclareVectorOutputPort(
                "state",
                qs.NUM_STATES,
                self._calc_state,
                prerequisites_of_calc={self.all_state_ticket()},
            )
            self._pose_port = None
            if T is float:
                self._pose_port = self.DeclareAbstractOutputPort(
                    "X_WB",
                    lambda: Value(RigidTransform()),
                    self._calc_pose,
                    prerequisites_of_calc={self.all_state_ticket()},
                )
                if self.projection_period > 0:
                    self.DeclarePeriodicUnrestrictedUpdateEvent(
                        self.projection_period, 0.0, self._project
                    )

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.params, other.projection_period, converter=converter)

        def get_rotor_speeds_squared_input_port(self):
            return self._u_port

        def get_disturbance_input_port(self):
            return self._d_port

        def get_state_output_port(self):
            return self._state_port

        def get_X_WB_output_port(self):
            if self._pose_port is None:
                raise RuntimeError("QuadrotorPlant: X_WB exists only for T = float")
            return self._pose_port

        def thrust_moment(self, omega2):
            """``(f, M)`` produced by squared rotor speeds (mixer matrix of Sec. 4.3)."""
            return self._mix @ np.asarray(omega2)

        def _calc_state(self, context, output):
            output.SetFromVector(context.get_continuous_state_vector().CopyToVector())

        def _calc_pose(self, context, output):
            x = context.get_continuous_state_vector().CopyToVector()
            Rm = qs.project_to_so3(x[qs.R].reshape(3, 3))
            output.set_value(RigidTransform(RotationMatrix(Rm), x[qs.P]))

        def _project(self, context, state):
            x = context.get_continuous_state_vector().CopyToVector()
            x[qs.R] = qs.project_to_so3(x[qs.R].reshape(3, 3)).reshape(9)
            state.get_mutable_continuous_state().SetFromVector(x)

        def DoCalcTimeDerivatives(self, context, derivatives):
            x = context.get_continuous_state_vector().CopyToVector()
            w2 = self._u_port.Eval(context)
            dist = self._d_port.Eval(context) if self._d_port.HasValue(context) else None
            if T is float:
                p = self.params
                if kernels.ENABLED:  # the compiled form of _quadrotor_dynamics_float
                    xd = kernels.quadrotor_xdot(
                        x, w2, self._mix, p.mass, p.gravity, self._J, self._Jinv,
                        self._zero_wrench if dist is None else dist, self._xdot,
                    )  # fmt: skip
                    derivatives.get_mutable_vector().SetFromVector(xd)
                    return
                fM = self._mix @ w2
                d = (0.0,) * 6 if dist is None else tuple(dist)
                xd = _quadrotor_dynamics_float(
                    x.tolist(), fM[0], fM[1:], p.mass, p.gravity, self._Jinvt, self._Jt, *d
                )
                derivatives.get_mutable_vector().SetFromVector(np.array(xd))
                return
            with np.errstate(invalid="ignore"):  # numpy probes Expression/AutoDiff arrays
                fM = self._mix @ w2
            xd = quadrotor_dynamics(
                x,
                fM[0],
                fM[1:],
                self.params,
                None if dist is None else dist[:3],
                None if dist is None else dist[3:],
            )
            derivatives.get_mutable_vector().SetFromVector(xd)

    return Impl


QuadrotorPlant = QuadrotorPlant_[None]


class QuadrotorGeometry(LeafSystem):
    """Registers the visual model ``package://tcbf_drake/vehicles/quadrotor.urdf`` with a
    ``SceneGraph`` and turns the pose ``X_WB`` into the ``FramePoseVector`` it needs.

    .. pydrake_system::

        name: QuadrotorGeometry
        input_ports:
        - X_WB
        output_ports:
        - geometry_pose
    """

    def __init__(self, scene_graph: SceneGraph, model_url: str = VISUAL_MODEL_URL):
        super().__init__()
        mbp = MultibodyPlant(0.0)
        mbp.RegisterAsSourceForSceneGraph(scene_graph)
        parser = ConfigureParser(Parser(mbp))
        (model,) = parser.AddModels(url=model_url)
        mbp.Finalize()
        body = mbp.GetBodyByName("base_link", model)
        self._source_id = mbp.get_source_id()
        self._frame_id = mbp.GetBodyFrameIdOrThrow(body.index())
        self._X_WB_port = self.DeclareAbstractInputPort("X_WB", Value(RigidTransform()))
        self._pose_port = self.DeclareAbstractOutputPort(
            "geometry_pose", lambda: Value(FramePoseVector()), self._calc
        )

    @property
    def source_id(self):
        return self._source_id

    def get_X_WB_input_port(self):
        return self._X_WB_port

    def get_geometry_pose_output_port(self):
        return self._pose_port

    def _calc(self, context, output):
        fpv = FramePoseVector()
        fpv.set_value(self._frame_id, self._X_WB_port.Eval(context))
        output.set_value(fpv)

    @staticmethod
    def AddToBuilder(builder, plant, scene_graph, name: str = "quadrotor_geometry"):
        """Add the geometry of ``plant`` (a float ``QuadrotorPlant``) to ``scene_graph``."""
        geom = builder.AddNamedSystem(name, QuadrotorGeometry(scene_graph))
        builder.Connect(plant.get_X_WB_output_port(), geom.get_X_WB_input_port())
        builder.Connect(
            geom.get_geometry_pose_output_port(), scene_graph.get_source_pose_port(geom.source_id)
        )
        return geom


def saturated(w2, omega2_max: float) -> np.ndarray:
    """1.0 where ``ω²`` leaves ``[0, ω²_max]`` (the mixer clips it there), else 0.0."""
    return ((w2 < 0.0) | (w2 > omega2_max)).astype(float)


class _SaturationFlags(LeafSystem):
    """1.0 where the unclipped ω² leaves ``[0, ω²_max]`` (:func:`saturated`; the mixer's
    ``saturated`` output)."""

    def __init__(self, omega2_max: float):
        super().__init__()
        self._max = float(omega2_max)
        self._in = self.DeclareVectorInputPort("unclipped", 4)
        self.DeclareVectorOutputPort(
            "saturated", 4, self._calc, prerequisites_of_calc={self._in.ticket()}
        )

    def _calc(self, context, output: BasicVector):
        w2 = self._in.Eval(context)
        output.SetFromVector(saturated(w2, self._max))


class RotorMixer(Diagram):
    """``(f, M) ↦ ω²`` by the inverse of the mixer matrix (Sec. 4.3), clipped to the rotor
    limits ``[0, ω²_max]``.

    .. pydrake_system::

        name: RotorMixer
        input_ports:
        - thrust_moment
        output_ports:
        - rotor_speeds_squared
        - saturated

    * ``thrust_moment`` (4): ``(f [N], M [N m])``.
    * ``rotor_speeds_squared`` (4): clipped ω² [(rad/s)²].
    * ``saturated`` (4): 1.0 where rotor i was clipped, else 0.0.

    Drake's C++ ``MatrixGain`` (the inverse mixer matrix) and ``Saturation``: no Python
    callback in the control loop (the same values as ``clip(mixer⁻¹ (f, M), 0, ω²_max)``,
    tested). Only ``saturated`` is a Python system, evaluated when something reads it (the
    flights recompute it from the logged input, :meth:`saturation_of`).
    """

    def __init__(self, params: QuadrotorParams | None = None):
        super().__init__()
        from pydrake.systems.framework import DiagramBuilder
        from pydrake.systems.primitives import MatrixGain, Saturation

        self.params = params if params is not None else load_vehicle()
        self.matrix = mixer_matrix(self.params)
        self.inverse = np.linalg.inv(self.matrix)
        b = DiagramBuilder()
        gain = b.AddNamedSystem("inverse_mixer", MatrixGain(self.inverse))
        clip = b.AddNamedSystem(
            "rotor_limits", Saturation(np.zeros(4), np.full(4, self.params.omega2_max))
        )
        flags = b.AddNamedSystem("saturation_flags", _SaturationFlags(self.params.omega2_max))
        b.Connect(gain.get_output_port(), clip.get_input_port())
        b.Connect(gain.get_output_port(), flags.get_input_port())
        b.ExportInput(gain.get_input_port(), "thrust_moment")
        b.ExportOutput(clip.get_output_port(), "rotor_speeds_squared")
        b.ExportOutput(flags.get_output_port(), "saturated")
        b.BuildInto(self)

    def get_thrust_moment_input_port(self):
        return self.GetInputPort("thrust_moment")

    def get_rotor_speeds_squared_output_port(self):
        return self.GetOutputPort("rotor_speeds_squared")

    def get_saturated_output_port(self):
        return self.GetOutputPort("saturated")

    def unclipped(self, fM) -> np.ndarray:
        """ω² = mixer⁻¹ (f, M) before clipping."""
        return self.inverse @ np.asarray(fM, dtype=float)

    def saturation_of(self, fM) -> np.ndarray:
        """The ``saturated`` output for inputs ``fM`` (4,) or (4, K): 1.0 where ``ω²`` leaves
        ``[0, ω²_max]`` (:func:`saturated`)."""
        w2 = self.inverse @ np.asarray(fM, dtype=float)
        return saturated(w2, self.params.omega2_max)


#: Default rotor floor of the filter's input set, as a fraction of the hover command ω²_hover.
ROTOR_FLOOR_FRACTION = 0.25


def rotor_polytope(params, floor_fraction: float = ROTOR_FLOOR_FRACTION):
    """``(G, h, vertices)`` of the filter's input set on ``(f, M)``: the rotor box
    ``ω²_min ≤ mixer⁻¹ (f, M) ≤ ω²_max`` with ``ω²_min = floor_fraction · mg/(4k_F)``.

    Why a floor: the rotor limits ``[0, ω²_max]`` would let the slack stage cut the thrust to
    0 N, and at zero thrust the box leaves no moment authority, so the attitude loop is lost
    and the vehicle tumbles (seen in forest_c). With the floor, every stage keeps
    ``f ≥ 4 k_F ω²_min`` and moments around it. ``floor_fraction = 0`` gives the plain limits.
    """
    if not 0.0 <= floor_fraction < 1.0:
        raise ValueError(f"rotor_polytope: floor_fraction must be in [0, 1), got {floor_fraction}")
    Mx = mixer_matrix(params)
    Minv = np.linalg.inv(Mx)
    lo = floor_fraction * params.hover_omega2
    G = np.vstack([Minv, -Minv])
    h = np.concatenate([np.full(4, params.omega2_max), np.full(4, -lo)])
    corners = np.array(list(itertools.product([lo, params.omega2_max], repeat=4)))
    return G, h, corners @ Mx.T
