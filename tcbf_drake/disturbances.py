"""Disturbances and faults as LeafSystems, wired by the builder from a scenario's
``disturbances:`` section (:class:`tcbf_drake.scenario.DisturbancesSection`); every random
source is seeded.

* :class:`WindDrag` — wind ``w = w̄ + g(t)`` with a gust ``g`` from a first-order
  Gauss–Markov process per axis, ``ġ = −(V/L) g + σ √(2V/L) ξ`` (white ``ξ``), which has the
  variance ``σ²`` and the correlation time ``L/V`` of the Dryden model's first-order
  (longitudinal) shaping filter; it is integrated exactly on a fixed step. The force is
  quadratic drag on the airspeed, ``F = c_d ‖w − v‖ (w − v)``, with ``c_d`` the vehicle file's
  ``drag_coefficient`` [N s²/m²]. Without a ``wind`` section the vehicle has no aerodynamic
  model (the paper's), so flights without disturbances are unchanged.
* :class:`RotorEfficiency` — between the mixer and the plant: rotor ``i``'s ``ω²`` times a
  factor from an onset time on (a partial loss of thrust and drag torque of that rotor).
* :class:`SensorNoise` — the state the controller and the filter see: ``p``, ``v``, ``Ω`` plus
  Gaussian noise, ``R`` turned by a random small rotation; resampled at the control rate. The
  plant, the loggers and the metrics keep the true state.
* a control delay — Drake's ``DiscreteTimeDelay`` of whole control ticks between the filter
  and the mixer.
* :class:`DisturbanceMonitor` — what the certificate can be told and checked against: the
  disturbance acceleration estimated from consecutive (measured) states and the thrust the
  mixer commands (after its clipping, so rotor saturation is not mistaken for a disturbance),
  ``d̂ = (v_k − v_{k−1})/T − ((f/m) R̄ e3 − g e3)`` (``R̄`` the mean attitude over the tick),
  low-pass filtered with time constant ``tau``; its output ``certificate_violated`` is 1 where
  ``‖d̂‖`` exceeds its threshold: the bound ``d̄`` the certificate assumed
  (``disturbances.bound``), plus ``monitor_floor``, plus an allowance for the declared velocity
  noise σ_v: the filtered estimate of differenced white noise has the standard deviation
  ``(a/T) √(2/(2 − a)) σ_v`` per axis (``a = 1 − e^{−T/τ}``), and the allowance is 5 of
  those on the norm, ``5 √3 (a/T) √(2/(2 − a)) σ_v`` (:func:`noise_allowance`). Under sensor
  noise the monitor is therefore blind below that level; it says so rather than flag noise.

The constant ``external_force`` (world, N) and ``external_torque`` (body, N m) are a
``ConstantVectorSource``; all wrenches are summed into the plant's ``disturbance`` input.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.math import RotationMatrix
from pydrake.systems.framework import BasicVector, LeafSystem

from tcbf_drake.drake_compat import Shared, shared_value
from tcbf_drake.quadrotor import state as qs


class WindDrag(LeafSystem):
    """Quadratic drag of the wind relative to the vehicle, with a Gauss–Markov gust.

    .. pydrake_system::

        name: WindDrag
        input_ports:
        - state
        output_ports:
        - wrench
        - wind

    Args:
        drag_coefficient: c_d [N s²/m²] ≥ 0.
        mean: w̄ [m/s], world frame (3).
        gust_sigma: σ [m/s] per axis ≥ 0.
        gust_length: L [m] > 0 (Dryden's scale length).
        airspeed: V [m/s] > 0 of the correlation time L/V.
        period: [s] > 0 of the gust update.
        seed: of the gust's random numbers.
    """

    def __init__(
        self,
        drag_coefficient: float,
        mean,
        gust_sigma: float = 0.0,
        gust_length: float = 10.0,
        airspeed: float = 2.0,
        period: float = 0.01,
        seed: int = 0,
    ):
        super().__init__()
        self.c_d = float(drag_coefficient)
        self.mean = np.asarray(mean, dtype=float).reshape(3)
        self.sigma = float(gust_sigma)
        beta = float(airspeed) / float(gust_length)
        self._phi = math.exp(-beta * period)  # exact one-step transition of the OU process
        self._q = self.sigma * math.sqrt(1.0 - self._phi**2)
        self._rng = np.random.default_rng(seed)
        self._x = self.DeclareVectorInputPort("state", qs.NUM_STATES)
        # the seed is a parameter (another flight of a reused diagram may draw other gusts)
        self._seed = self.DeclareAbstractParameter(shared_value(int(seed)))
        self._gust = self.DeclareDiscreteState(self._start(int(seed)))
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        # every simulation restarts the seeded sequence (a diagram flown twice, e.g. reused
        # by simulate.fly, flies the same gusts)
        self.DeclareInitializationDiscreteUpdateEvent(self._restart)
        self.DeclareVectorOutputPort("wrench", 6, self._wrench)
        self.DeclareVectorOutputPort("wind", 3, self._wind)

    def _start(self, seed: int) -> np.ndarray:
        """The gust at t = 0 of ``seed``: a draw of the stationary distribution."""
        return self.sigma * np.random.default_rng(seed + 1).standard_normal(3)

    def set_seed(self, context, seed: int) -> None:
        """Draw the gusts of ``seed`` in ``context`` (this system's context)."""
        context.get_mutable_abstract_parameter(self._seed).set_value(Shared(int(seed)))

    def _restart(self, context, discrete_state):
        seed = context.get_abstract_parameter(self._seed).get_value().value
        self._rng = np.random.default_rng(seed)
        discrete_state.get_mutable_vector(self._gust).SetFromVector(self._start(seed))

    def _update(self, context, discrete_state):
        g = context.get_discrete_state(self._gust).CopyToVector()
        g = self._phi * g + self._q * self._rng.standard_normal(3)
        discrete_state.get_mutable_vector(self._gust).SetFromVector(g)

    def _wind(self, context, output: BasicVector):
        output.SetFromVector(self.mean + context.get_discrete_state(self._gust).CopyToVector())

    def _wrench(self, context, output: BasicVector):
        w = self.mean + context.get_discrete_state(self._gust).CopyToVector()
        rel = w - self._x.Eval(context)[qs.V]
        F = self.c_d * np.linalg.norm(rel) * rel
        output.SetFromVector(np.concatenate([F, np.zeros(3)]))


class RotorEfficiency(LeafSystem):
    """``ω²`` of rotor ``rotor`` (1–4) times ``factor`` from ``onset`` [s] on.

    .. pydrake_system::

        name: RotorEfficiency
        input_ports:
        - rotor_speeds_squared
        output_ports:
        - rotor_speeds_squared

    Args:
        rotor: 1..4 (the mixer's numbering: rotor 1 on +x).
        factor: in [0, 1]; 0.8 is a 20% loss.
        onset: [s] ≥ 0.
    """

    def __init__(self, rotor: int, factor: float, onset: float = 0.0):
        super().__init__()
        self.scale = np.ones(4)
        self.scale[int(rotor) - 1] = float(factor)
        self.onset = float(onset)
        self._in = self.DeclareVectorInputPort("rotor_speeds_squared", 4)
        self.DeclareVectorOutputPort("rotor_speeds_squared", 4, self._calc)

    def _calc(self, context, output: BasicVector):
        w2 = self._in.Eval(context)
        output.SetFromVector(w2 * self.scale if context.get_time() >= self.onset else w2)


def _small_rotation(axis_angle) -> np.ndarray:
    """``exp([θ]×)``: the rotation by ``‖θ‖`` about ``θ/‖θ‖`` (Drake's ``AngleAxis``)."""
    th = float(np.linalg.norm(axis_angle))
    if th < 1e-15:
        return np.eye(3)
    return RotationMatrix(AngleAxis(th, np.asarray(axis_angle) / th)).matrix()


class SensorNoise(LeafSystem):
    """The measured state: ``p + n_p``, ``v + n_v``, ``R exp([n_R]×)``, ``Ω + n_Ω``, Gaussian and
    resampled every ``period``.

    .. pydrake_system::

        name: SensorNoise
        input_ports:
        - state
        output_ports:
        - measured_state

    Args:
        position, velocity: σ [m], [m/s].  attitude_deg: σ [deg] per axis.  rates: σ [rad/s].
        period: [s] (the control period).  seed: of the noise.
    """

    def __init__(self, position, velocity, attitude_deg, rates, period, seed=0):
        super().__init__()
        self.sigmas = (float(position), float(velocity), math.radians(attitude_deg), float(rates))
        self._seed = self.DeclareAbstractParameter(shared_value(int(seed)))
        self._rng = np.random.default_rng(seed)
        self._x = self.DeclareVectorInputPort("state", qs.NUM_STATES)
        self._meas = self.DeclareDiscreteState(qs.NUM_STATES)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareInitializationDiscreteUpdateEvent(self._restart)
        self.DeclareStateOutputPort("measured_state", self._meas)

    def set_seed(self, context, seed: int) -> None:
        """Draw the noise of ``seed`` in ``context`` (this system's context)."""
        context.get_mutable_abstract_parameter(self._seed).set_value(Shared(int(seed)))

    def _restart(self, context, discrete_state):
        """Every simulation restarts the seeded sequence, then draws the first measurement."""
        self._rng = np.random.default_rng(
            context.get_abstract_parameter(self._seed).get_value().value
        )
        self._update(context, discrete_state)

    def _update(self, context, discrete_state):
        x = np.array(self._x.Eval(context), dtype=float)
        sp, sv, sR, sw = self.sigmas
        n = self._rng.standard_normal(12)
        x[qs.P] += sp * n[0:3]
        x[qs.V] += sv * n[3:6]
        R = x[qs.R].reshape(3, 3) @ _small_rotation(sR * n[6:9])
        x[qs.R] = R.reshape(-1)
        x[qs.W] += sw * n[9:12]
        discrete_state.get_mutable_vector(self._meas).SetFromVector(x)


#: Default time constant [s] of the monitor's low-pass filter.
TAU = 0.1


def noise_allowance(velocity_sigma: float, period: float, tau: float = TAU) -> float:
    """``5 √3 (a/T) √(2/(2 − a)) σ_v`` [m/s²], ``a = 1 − e^{−T/τ}``: five standard deviations
    (on the norm of 3 axes) of the monitor's estimate under white velocity noise σ_v."""
    a = 1.0 - math.exp(-period / tau)
    return 5.0 * math.sqrt(3.0) * (a / period) * math.sqrt(2.0 / (2.0 - a)) * velocity_sigma


class DisturbanceMonitor(LeafSystem):
    """Estimates the disturbance acceleration ``d̂`` [m/s²] once per control tick and flags
    where ``‖d̂‖`` exceeds the certificate's bound (module docstring).

    .. pydrake_system::

        name: DisturbanceMonitor
        input_ports:
        - state
        - rotor_speeds_squared
        output_ports:
        - disturbance_estimate
        - certificate_violated

    Args:
        mass, gravity: [kg], [m/s²].  k_f: the rotors' thrust coefficient [N/(rad/s)²].
        threshold: [m/s²] ≥ 0 above which ``‖d̂‖`` is flagged (the certificate's bound plus
            the allowances, see the module docstring).
        period: T [s], the control period.
        tau: [s] > 0, time constant of the estimate's low-pass filter.
    """

    def __init__(self, mass, gravity, k_f, threshold, period, tau=TAU):
        super().__init__()
        self.m, self.g, self.k_f = float(mass), float(gravity), float(k_f)
        self.bound = float(threshold)
        self.T = float(period)
        self._a = 1.0 - math.exp(-self.T / float(tau))
        self._x = self.DeclareVectorInputPort("state", qs.NUM_STATES)
        self._u = self.DeclareVectorInputPort("rotor_speeds_squared", 4)
        # previous (v, body z, f), the estimate, the flag, a started flag
        self._prev = self.DeclareDiscreteState(8)
        self._est = self.DeclareDiscreteState(3)
        self._flag = self.DeclareDiscreteState(1)
        self.DeclarePeriodicDiscreteUpdateEvent(self.T, 0.0, self._update)
        self.DeclareStateOutputPort("disturbance_estimate", self._est)
        self.DeclareStateOutputPort("certificate_violated", self._flag)

    def _update(self, context, discrete_state):
        x = self._x.Eval(context)
        f = self.k_f * float(np.sum(self._u.Eval(context)))
        prev = context.get_discrete_state(self._prev).CopyToVector()
        est = context.get_discrete_state(self._est).CopyToVector()
        v, bz = np.asarray(x[qs.V]), np.asarray(x[qs.BODY_Z])
        flag = 0.0
        if prev[7] > 0.5:  # a previous tick exists
            bz_mean = 0.5 * (prev[3:6] + bz)
            model = (prev[6] / self.m) * bz_mean - np.array([0.0, 0.0, self.g])
            raw = (v - prev[0:3]) / self.T - model
            if np.all(np.isfinite(raw)):
                est = est + self._a * (raw - est)
            flag = float(np.linalg.norm(est) > self.bound)
        discrete_state.get_mutable_vector(self._prev).SetFromVector(
            np.concatenate([v, bz, [f, 1.0]])
        )
        discrete_state.get_mutable_vector(self._est).SetFromVector(est)
        discrete_state.get_mutable_vector(self._flag).SetFromVector([flag])


class WrenchSum(LeafSystem):
    """The sum of ``n`` wrench inputs (6: F_W [N], τ_B [N m]) and an optional ``external`` one
    (zero when unconnected: the navigation diagram's exported ``disturbance`` input).

    .. pydrake_system::

        name: WrenchSum
        input_ports:
        - wrench_0
        - ...
        - external (optional)
        output_ports:
        - wrench

    Args:
        n: the number of internal wrench inputs (≥ 0).
    """

    def __init__(self, n: int):
        super().__init__()
        self._ins = [self.DeclareVectorInputPort(f"wrench_{i}", 6) for i in range(int(n))]
        self._ext = self.DeclareVectorInputPort("external", 6)
        self.DeclareVectorOutputPort("wrench", 6, self._calc)

    def get_external_input_port(self):
        return self._ext

    def _calc(self, context, output: BasicVector):
        total = np.zeros(6)
        for port in self._ins:
            total += port.Eval(context)
        if self._ext.HasValue(context):
            total += self._ext.Eval(context)
        output.SetFromVector(total)
