"""The ``braking`` formulation (the default): safe with any nominal controller because the filter
owns the realisation, with a Σ1 barrier that is valid under the bounded thrust vector, an
attitude envelope on the moments, the floor as an obstacle, and a continuous hand-back.

The QP (solved by :class:`~tcbf_drake.safety.filter.TcbfFilter`) is on the abstract input
``a`` [m/s²] with the braking-distance rows (B3) of :mod:`tcbf_drake.core.braking`, one per
inflated sphere, per kept half-space (the floor always; the other faces of the bounds box
with ``keep_inside``) and per other shape, static or moving (:mod:`tcbf_drake.core.shapes`;
the moving ones' rows read the time, which the filter passes: :attr:`time_varying`), over
the :class:`~tcbf_drake.safety.formulations.ThrustVectorSet`. The builder checks that the set
contains the ball ``‖a‖ ≤ a_b + ε`` (every row feasible alone).

**The nominal acceleration** ``a_nom`` is a *hint*: the controller's ``a_nom`` output when it
has one, else the acceleration its command intends, read off ``u_nom`` by predicting the body
axis a horizon ``τ`` ahead under the commanded moments:
``θ = τ Ω + ½ τ² J⁻¹(M_nom − Ω × JΩ)`` (body), ``b̂3 = R (e3 + θ × e3)/‖·‖`` (tilt clamped to the
thrust set's), ``a_nom = (f_nom/m) b̂3 − g e3``. Safety never depends on it: it only sets the
QP's target (and so how smooth the flight is).

**When the filter engages.** A tick is *engaged* when (i) ``a_nom`` violates a row, or (ii) the
acceleration ``u_nom`` realises *now*, ``(f_nom/m) R e3 − g e3``, violates a row, or (iii) the
nominal moments leave the attitude envelope (below). Otherwise, and when no hand-back is under
way, ``u_nom`` passes bit for bit.

**The QP's target** on an engaged tick is not ``a_nom`` itself but
``(a_push + β a_now)/(1 + β)``: ``a_nom`` with the deadlock-breaking push (below), pulled toward
the acceleration the vehicle realises now, ``a_now = (f_nom/m) R e3 − g e3`` (``β`` =
``realisable_weight``), and moved from the previous tick's target by at most
``target_rate · Δt``. The rows stay hard, so ``a*`` is safe whatever the target; the target only
makes ``a*`` a command the attitude loop can follow (measured: without the pull and the rate
limit the realised acceleration lagged the command by 5–13 m/s² (p99) in the cluttered worlds
and the flights entered the inflated set; with them, 0.5–6 m/s²).

**The filter's own realisation** of the QP's ``a*`` (``w = a* + g e3``), never a correction of
``u_nom``:

* moments: the geometric attitude law toward ``R_d(w)`` (body z along ``w``, the vehicle's own
  heading), ``M_own = J(−k_R e_R(R_d) − k_Ω (Ω − Rᵀω_d)) + Ω × JΩ`` (Lee et al.'s law), with the
  desired rate optionally fed forward from the change of the command between ticks,
  ``ω_d = z_d,prev × z_d / Δt`` (world frame, capped at ``feedforward_rate``; set it to 0 for a
  vehicle with input delay and sensor noise, ``BrakingGains``) of the command
  low-passed with ``τ_ff`` (``feedforward_tau``: the raw command carries the sensor noise,
  differentiated at 500 Hz);
* thrust: ``f_own = m w·R e3``, raised where needed so that the *realised* acceleration
  ``(f/m) R e3 − g e3`` meets every row whose normal is within 70° of the body axis
  (:data:`THRUST_ROW_COSINE`), in ``[rotor_floor · m g, thrust_fraction · f_max]``.

**The disturbance observer** (a disturbance-observer-based realisation; outside the paper). The
rows ask for the *realised* acceleration ``a*``; wind, a weak rotor or a push add an unknown
``d`` to it: ``v̇ = (f/m) R e3 − g e3 + d``. Every tick the filter compares the measured change of
velocity with what its model predicts from the thrust it applied at the previous tick (through
the mixer's clip, so a saturated command is not read as a disturbance),
``r = (v − v_prev)/Δt − ((f_prev/m) ½(b̂3,prev + b̂3) − g e3)``, and low-passes it,
``d̂ ← d̂ + (1 − e^{−Δt/τ_d}) (r − d̂)`` (``τ_d`` = ``disturbance_tau``, 0 turns it off; the
estimate runs on every tick, engaged or not, and never changes a passed ``u_nom``). The owned
realisation then aims at ``w = a* + g e3 − d̂`` (``‖d̂‖`` capped at ``disturbance_cap``): the
thrust, the attitude target, the realised rows on the thrust and the engagement test all use
it, and the owned thrust may exceed the QP set's ceiling by ``m ‖d̂‖``. What it buys: the
realisation error ``e_a`` the rows budget as ``ε`` shrinks to ``d − d̂`` plus the attitude lag
instead of ``d`` itself (measured: a constant 6 m/s² push down kept the inflated floor with it
and hit the ground without it; README's severe-fault table).

**Attitude envelope** (a CBF on the moments; catches a nominal whose moment command has drifted
from the state, e.g. an LQR that was overridden for a while): the tilt barrier
``h_θ = e3ᵀR e3 − cos θ_env`` of relative degree 2,
``ḧ_θ + 2 k_e ḣ_θ + k_e² h_θ ≥ 0`` with ``ḣ_θ = (−R₂₁, R₂₀, 0)·Ω`` and
``ḧ_θ = e3ᵀR(Ω × (Ω × e3)) + (−R₂₁, R₂₀, 0)·Ω̇``, and the rate barrier
``h_Ω = Ω_env² − ‖Ω‖²``, ``ḣ_Ω = −2 Ω·Ω̇ ≥ −k_e h_Ω``, with ``Ω̇ = J⁻¹(M − Ω × JΩ)``: two rows
linear in ``M``. Whenever the filter is engaged or handing back, the applied moments are
projected onto them inside the rotor box at the applied thrust (exact least-distance projection);
where the box cannot give the moment the envelope asks for at the applied thrust, the thrust is
raised to the hover thrust ``m g`` for moment room (at the thrust floor every rotor sits at its
floor and no roll or pitch moment is left: measured under a severe gust with a rotor loss, the
vehicle tipped past 90° with zero moments applied); where it cannot give them there either, the
moments stay the box-fitted ones (the rotor box wins: the mixer would clip them anyway).

**Entering and leaving** (the jump in ``M``). The filter keeps an engagement weight ``λ ∈ [0, 1]``
in its discrete state. The applied input is ``u = (1 − λ) u_nom + λ u_own`` (then the envelope
projection); ``λ`` rises by ``Δt/T_in`` per engaged tick and falls by ``Δt/T_out`` per tick that is
not engaged, and ``u_nom`` passes bit for bit once ``λ = 0``. So between consecutive ticks the
blend moves ``M`` by at most ``(Δt/T)‖M_nom − M_own‖`` plus the change of ``M_nom`` and ``M_own``
themselves: with the defaults (500 Hz, ``T_in = 0.01 s``, ``T_out = 0.3 s``) a fifth of the gap
per tick on entry and 1/150 of it on the way out.

**Deadlock breaking**: the acceleration formulation's push (:func:`~tcbf_drake.safety.
formulations.circulation_push`) on the rows ``a_nom`` violates, around the obstacle (zero for
the floor and for obstacles straight above or below); only the QP's target changes. That push
weakens under the nominal's own pull (its gain is reduced by the tangential drive), so a
nominal that pulls back toward its straight line holds the vehicle at rest in front of a wide
face, where the two balance (measured: an LQR and a PD at the bench of ``shapes_low_ceiling``).
So the push can **escalate** with a *stuck measure* ``σ ∈ [0, 2]`` kept in the memory: ``σ ← σ
+ Δt/T_e`` on a tick where ``a_nom`` violates a row with a horizontal normal and the progress
along it is slow, ``v·a_nom/‖a_nom‖ < v_e`` (sliding sideways along a face is not progress;
creeping forward through a gap is), ``σ ← σ − Δt/T_e`` on a tick with progress, and ``σ ←
min(σ, 1) − Δt/T_e`` on a tick where ``a_nom`` meets those rows (``T_e, v_e`` =
``escalation_time``, ``escalation_speed``). While ``σ ≥ 1`` the obstacles' push is the
roundabout of the fleets' pair rows (``circulation_push`` with ``slide`` =
``escalation_slide``): the drive into the rows is taken out of the target and the speed along
the circulation is driven to ``escalation_slide``, whatever the nominal's pull. Its *sense*
(±1, kept in the memory with ``σ``) is chosen on each tick ``σ`` reaches 1, as the one whose
target the obstacles' rows admit the better (:meth:`BrakingFormulation.escalation_sense`): in
a wedge between two obstacles the counter-clockwise roundabout along one runs into the other.
From that tick until ``σ`` is back at 0 the filter is *escalated*, and the target starts from
``a_nom`` cut to the braking budget ``‖a_nom‖ ≤ a_b``. Each rule is measured
(docs/obstacles.md): without the cut, a nominal held back for seconds sprinted round the
corner at 3 m/s once the rows let it, the owned attitude loop lagged the flip of ``a*`` and the
vehicle touched the bench; with the cut from the first stuck tick instead, an SE(3) vehicle
creeping past a sphere at 0.2 m/s was stalled by it, escalated and sent the long way round;
with ``σ`` held while the vehicle moved, or falling only slowly once ``a_nom`` met the rows,
the roundabout stayed on after the obstacle had been rounded and drove the vehicle along the
world's wall; with the counter-clockwise sense always, the vehicle stayed at rest in a
wedge. On by default (``escalation_time`` = 2 s; :class:`BrakingGains` has the measurements;
0 turns it off). A local rule, on the obstacles only: with the world box's faces in it, a
nominal pushing into a wall kept ``σ`` at its top, and a roundabout whose sense had been
chosen at an obstacle slid the vehicle along the wall away from the goal (measured once,
docs/obstacles.md), so the faces are left out (:meth:`escalation_rows`). A
fleet's vehicle whose ``a_nom`` drives into another vehicle too is not stuck on an obstacle:
the jam is the pair rows' (their own roundabout), and ``σ`` falls (docs/fleets.md).

What the guarantee is, and what it is not: the rows are a valid CBF condition for Σ1 under the
bounded input (:mod:`tcbf_drake.core.braking`), tightened by ``ε``; the realisation error of the
owned attitude loop is reported on ``realisation_error`` and is not bounded by a proof here (the
attitude loop's transient after the nominal hands over an arbitrary attitude is the remaining
assumption; README reports it in flight and the states where the tick cannot meet a row).
**The backup check** (``backup_horizon`` > 0, opt-in; :mod:`tcbf_drake.safety.backup`) closes
that gap on the model: the tick's final input, whatever produced it (the pass-through, the owned
realisation, the envelope), is applied only if the whole vehicle simulated under it for one tick
and then under a braking backup law comes to rest outside every inflated static obstacle;
otherwise the backup law's input is applied (where it is itself verified) and the engagement
weight set to 1. By induction every state
of the flight is then recoverable (the backup from it keeps the inflated set), with the rotor
box, the mixer's clip and the attitude dynamics in the check and no ``ε`` assumed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tcbf_drake.core.braking import BrakingBarrier, speed_limit_rows
from tcbf_drake.quadrotor.params import mixer_matrix
from tcbf_drake.safety import backup, braking_tick, ldp  # noqa: F401 (registers its warm-up)
from tcbf_drake.safety.braking_tick import NO_GRID, NO_PAIRS
from tcbf_drake.safety.formulations import (
    ThrustVectorSet,
    _e_R,
    attitude_envelope_rows,
    push_on_violated_rows,
)
from tcbf_drake.safety.protocol import FormulationDefaults

#: The thrust alone is made to meet a row at the tick only where the body axis is within
#: ``acos(0.34) ≈ 70°`` of the row's normal (nearer the horizontal the thrust needed grows
#: without bound, and a large thrust along a misaligned axis is itself the error).
THRUST_ROW_COSINE = 0.34


def braking_thrust_set(params, gains, rotor_floor: float = 0.0, max_tilt_deg: float = 45.0):
    """The QP's :class:`ThrustVectorSet`: floor ``max(rotor_floor, thrust_floor)`` g, the tilt
    limit, and the ceiling ``thrust_ceiling · g`` (``thrust_fraction`` of the rotors' total)."""
    ceiling = gains.thrust_ceiling * params.mass * params.gravity / params.max_thrust
    return ThrustVectorSet(
        floor_fraction=max(rotor_floor, gains.thrust_floor),
        max_tilt_deg=max_tilt_deg,
        thrust_fraction=min(ceiling, 1.0),
    )


def _turns(a_nom, A, b) -> bool:
    """Whether ``a_nom`` violates a row that the deadlock breaking turns around (a normal with a
    horizontal part: not the floor's, a ceiling's or another level face's)."""
    bad = np.asarray(A @ a_nom < b)
    return bool(np.any(bad & (np.hypot(A[:, 0], A[:, 1]) > 1e-9 * np.abs(A[:, 2]))))


def _fit_scale(base, d, lo, hi) -> float:
    """The largest ``s ∈ [0, 1]`` with ``lo ≤ base + s d ≤ hi`` per rotor (``base`` inside)."""
    s = 1.0
    for b_i, d_i in zip(base.tolist(), d.tolist(), strict=True):
        if d_i > 0.0 and b_i + d_i > hi:
            s = min(s, max(0.0, (hi - b_i) / d_i))
        elif d_i < 0.0 and b_i + d_i < lo:
            s = min(s, max(0.0, (lo - b_i) / d_i))
    return s


@dataclass
class BrakingGains:
    """Gains of the ``braking`` formulation (module docstring; scenario ``filter`` fields of the
    same names).

    Attributes:
        a_brake: braking budget ``a_b`` [m/s²] of the barrier (B1).
        k_brake: ``k`` [1/s] of ``α(s) = k s``.
        epsilon: ``ε`` [m/s²], the realisation bound in the rows (B3).
        k_R, k_Omega: the owned attitude law's gains [1/s², 1/s].
        t_in, t_out: [s] the engagement weight's rise and fall times.
        intent_horizon: ``τ`` [s] of the nominal intent read off ``u_nom``.
        tilt_envelope_deg: ``θ_env`` [deg]; rate_envelope: ``Ω_env`` [rad/s]; k_envelope:
            ``k_e`` [1/s] of the attitude envelope.
        circulation: κ ≥ 0 of the deadlock breaking (0 disables it).
        realisable_weight: ``β ≥ 0``: on engaged ticks the QP's target is
            ``(a_nom + β a_now)/(1 + β)``, ``a_now = (f_nom/m) R e3 − g e3`` (module docstring).
        target_rate: [m/s³] the fastest the QP's target moves while engaged (0: no limit).
        feedforward_rate: [rad/s] the cap on the desired body rate fed forward from the change
            of the command between ticks (0: no feed-forward). Measured on the fault
            benchmark's *moderate* level (gusts, a weak rotor, sensor noise and a 20 ms input
            delay together; 20 flights): with the default 5 rad/s 12 of 20 flights are unsafe,
            with 2 rad/s 11, with 1 rad/s 3, with 0 none (the fed-forward rate of a command
            that the delayed vehicle lags pumps the attitude loop; low-passing it harder,
            ``feedforward_tau`` 0.02–0.035 s, made it worse). Not the default because without
            it, undisturbed, a forest_d flight enters the inflated set by 3 cm and the head-on
            deadlock with ``circulation = 0`` by 2.6 cm (README, "Disturbances and faults").
        feedforward_tau: ``τ_ff`` [s] of the low-pass filter on the command whose rate is fed
            forward (0: the raw command; measured: with the raw command, 5 cm/s of velocity
            noise made the fed-forward rate jump by several rad/s per tick and 4 of 6
            straight-line flights collided; with 0.01 s, none; 0.05 s lagged the command
            enough that a forest_d flight touched a sphere).
        thrust_floor: the lowest vertical specific thrust of the QP's thrust-vector set and the
            lowest thrust of the owned realisation, as a fraction of ``g`` (resp. ``m g``); above
            the rotor floor so that the rotors keep moment authority (at the rotor floor's
            thrust every rotor sits at its floor and no moment is left).
        speed_smoothing: ``σ`` [m/s] of the barrier's smooth approach speed
            (:mod:`tcbf_drake.core.braking`).
        reaction_time: ``τ_r`` [s] of the barrier's stopping distance ``τ_r Q + Q²/(2 a_b)``
            (:mod:`tcbf_drake.core.braking`): the time the owned attitude loop needs to turn
            the thrust toward the braking direction.
        thrust_ceiling: the largest specific thrust ``‖a + g e3‖`` of the QP's set, as a
            fraction of ``g`` (the filter never commands more than this plus the disturbance
            compensation ``m ‖d̂‖``, whatever the nominal asks: measured, an SE(3) nominal held
            back by the filter for seconds asked for 23 m/s² once released and flew the
            vehicle out of the world at 12 m/s).
        disturbance_tau: ``τ_d`` [s] of the disturbance observer of the owned realisation
            (module docstring); 0 disables the compensation (``d̂ = 0``).
        disturbance_cap: [m/s²] the largest ``‖d̂‖`` the realisation compensates.
        broad_phase_rows: with at least this many rows the compiled tick computes only the
            rows that can matter (:mod:`tcbf_drake.core.broad_phase`; the others report a
            lower bound of their ``b1``); 0: never.
        pair_slide_speed: [m/s] the roundabout speed of a fleet's deadlock breaking on the
            pair rows (``slide`` of :func:`~tcbf_drake.safety.formulations.circulation_push`;
            0: the obstacles' push).
        pair_release_speed: [m/s] the speed away from the neighbours that roundabout asks
            for while its rows are violated, so that a ring of vehicles widens and can turn
            (``release`` of :func:`~tcbf_drake.safety.formulations.circulation_push`; 0, the
            default: none). Measured (antipodal swaps, SE(3) nominals, docs/fleets.md): with
            16 vehicles 0 and 0.3 m/s left them in a ring at rest, none arrived, and with
            0.6 every one arrived; but with 10 spheres in the middle 0.6 m/s made 3 of 4
            vehicles touch a sphere (1 without it) and 1 of 8 (none without it). Safety first:
            off unless set, for open swaps.
        fleet_speed_limit: [m/s] the speed a fleet's vehicle keeps below (a CBF row,
            :func:`~tcbf_drake.core.braking.speed_limit_rows`; 0: none; a single vehicle has
            none). Measured (16 vehicles swapping across a circle, with the first, row-by-row
            roundabout; docs/fleets.md): without it the SE(3) nominals, far behind their
            references after the roundabout, sprinted out at 5 m/s, the owned attitude loop
            lagged by 10–13 m/s² and two vehicles' bodies touched (4 mm); with 2.5 m/s none
            did.
        backup_horizon: [s] the backup check (:mod:`tcbf_drake.safety.backup`): every applied
            input is verified by simulating the whole vehicle for one tick under it and then
            under the backup law until rest, within this horizon; an input that is not verified
            is replaced by the backup law's (where that is verified). 0 (the default): off; a
            fleet refuses it (the other vehicles are not in the check).
        backup_gain: ``k_v`` [1/s] of the backup law's braking command ``−sat(k_v v)``.
        backup_brake: [m/s²] the saturation of that command (the backup's deceleration).
        escalation_time: [s] the deadlock breaking's escalation (module docstring): the stuck
            measure ``σ`` rises by ``Δt/escalation_time`` on a tick where ``a_nom`` violates a
            row and the progress along it is slower than ``escalation_speed``, falls by as
            much on a tick with progress and drops below 1 on a tick where ``a_nom`` meets
            the rows (``σ ∈ [0, 2]``); while ``σ ≥ 1`` the obstacles' push is the roundabout at
            ``escalation_slide`` in the sense the rows admit, and from then until ``σ`` is back
            at 0 ``a_nom`` is cut to ``a_b``. 0: off. Measured with 2 s (the default): the 84
            shipped flights (SE(3), LQR and the test suite's PD) all arrive (81 with 0: the LQR
            and the PD round the bench of ``shapes_low_ceiling``, the PD backs out of the
            poles' pocket of ``shapes_poles``, flown 24 s for it), all safe, inflated clearance
            ≥ +0.045 m, no slack tick; in the 100-world straight-planner campaign (seed 2026)
            the SE(3) and the LQR flights arrive in 98 each, as with 0, all safe; the two
            wedges where both stop are escaped, late: flown 25 s, their six flights (SE(3), LQR,
            PD) arrive (docs/obstacles.md). With 0.5 s the bench is rounded too, but in
            ``forest_c`` all three controllers, slowed at a sphere on the RRT* path for about a
            second, were turned back and stopped 4.9–5.5 m short (measured with an earlier rule:
            the cut from the first stuck tick); with 1 s the PD was.
        escalation_speed: [m/s] a tick with a violated row counts as stuck when the progress
            along ``a_nom``, ``v·a_nom/‖a_nom‖``, is below this.
        escalation_slide: [m/s] the roundabout's speed along the obstacles once stuck
            (``slide`` of :func:`~tcbf_drake.safety.formulations.circulation_push`).
    """

    a_brake: float = 3.0
    k_brake: float = 2.0
    epsilon: float = 1.0
    k_R: float = 300.0
    k_Omega: float = 35.0
    t_in: float = 0.01
    t_out: float = 0.3
    intent_horizon: float = 0.1
    tilt_envelope_deg: float = 60.0
    rate_envelope: float = 15.0
    k_envelope: float = 20.0
    circulation: float = 0.5
    realisable_weight: float = 1.0
    target_rate: float = 60.0
    feedforward_rate: float = 5.0
    feedforward_tau: float = 0.01
    thrust_floor: float = 0.5
    speed_smoothing: float = 0.2
    reaction_time: float = 0.1
    thrust_ceiling: float = 2.0
    disturbance_tau: float = 0.1
    disturbance_cap: float = 19.62
    broad_phase_rows: int = 64
    pair_slide_speed: float = 0.5
    pair_release_speed: float = 0.0
    fleet_speed_limit: float = 2.5
    backup_horizon: float = 0.0
    backup_gain: float = 6.0
    backup_brake: float = 6.0
    escalation_time: float = 2.0
    escalation_speed: float = 0.1
    escalation_slide: float = 1.0

    def validate(self) -> None:
        for name in (
            "a_brake",
            "k_brake",
            "k_R",
            "k_Omega",
            "t_in",
            "t_out",
            "intent_horizon",
            "rate_envelope",
            "k_envelope",
            "speed_smoothing",
            "thrust_ceiling",
        ):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"BrakingGains: {name} must be finite and > 0, got {value!r}")
        for name in (
            "epsilon",
            "circulation",
            "realisable_weight",
            "target_rate",
            "feedforward_rate",
            "feedforward_tau",
            "disturbance_tau",
            "disturbance_cap",
            "reaction_time",
            "pair_slide_speed",
            "pair_release_speed",
            "fleet_speed_limit",
            "backup_horizon",
            "backup_gain",
            "backup_brake",
            "escalation_time",
            "escalation_speed",
            "escalation_slide",
        ):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ValueError(f"BrakingGains: {name} must be finite and >= 0, got {value!r}")
        n = self.broad_phase_rows
        if isinstance(n, bool) or not isinstance(n, int) or not 0 <= n <= 10**9:
            raise ValueError(f"BrakingGains: broad_phase_rows must be an integer >= 0, got {n!r}")
        if not 0 < self.tilt_envelope_deg < 90:
            raise ValueError(
                f"BrakingGains: tilt_envelope_deg must be in (0, 90), got {self.tilt_envelope_deg}"
            )


class BrakingFormulation(FormulationDefaults):
    """The ``braking`` formulation (module docstring) for the 18-state quadrotor.

    Args:
        barrier: :class:`~tcbf_drake.core.braking.BrakingBarrier` (its ``ε`` is used).
        params: vehicle parameters (m, g, J, f_max).
        period: the filter's tick ``Δt`` [s].
        gains: :class:`BrakingGains` (its ``a_brake``/``k_brake``/``epsilon`` are the
            barrier's; the others are read here).
        thrust_set: :class:`ThrustVectorSet` (the QP's input set on ``a``; default: the
            :func:`braking_thrust_set` of ``gains``).
        pairs: :class:`~tcbf_drake.core.braking.ReciprocalPairs` of a fleet of
            ``pairs.count + 1`` vehicles (or ``None``): the filter's ``state`` input is then
            this vehicle's 18 states followed by every vehicle's position and velocity (6 each,
            in fleet order, this one's included: :class:`tcbf_drake.fleet.FleetPositions`),
            and the rows end with one pair row (R2) per other vehicle. The tick then runs the
            general (Python) path: the compiled whole tick has no pair rows.
        fleet_index: this vehicle's place in the fleet (its own entry is skipped).

    With pairs and ``gains.fleet_speed_limit`` > 0, the rows end with the speed limit
    (:func:`~tcbf_drake.core.braking.speed_limit_rows`) after the pair rows.

    Raises:
        ValueError: the thrust-vector set does not contain the ball ``‖a‖ ≤ a_b + ε`` (a row
            could then be infeasible on its own), or bad gains.
    """

    name = "braking"
    nominal_input_size = 3
    #: (λ, the QP's target (3), the previous command a* (3), the observer's previous velocity
    #: (3), body axis (3) and realised thrust (1; 0: no previous tick), its estimate d̂ (3),
    #: the push's escalation σ (1) and its roundabout's sense (1: ±1 from the tick σ reaches 1
    #: until it is back at 0, else 0))
    memory_size = 19

    def __init__(
        self,
        barrier: BrakingBarrier,
        params,
        *,
        period,
        gains=None,
        thrust_set=None,
        pairs=None,
        fleet_index: int = 0,
    ):
        self.gains = gains or BrakingGains()
        self.gains.validate()
        if not (np.isfinite(period) and period > 0):
            raise ValueError(f"BrakingFormulation: period must be > 0 s, got {period}")
        self.barrier = barrier
        self.params = params
        self.period = float(period)
        self.thrust_set = thrust_set or braking_thrust_set(params, self.gains)
        self.G, self.h, self.vertices = self.thrust_set.polytope(
            params.mass, params.gravity, params.max_thrust
        )
        self.inscribed_radius = float(np.min(self.h))  # G has unit rows: the ball at a = 0
        need = barrier.a_brake + barrier.epsilon
        if need > self.inscribed_radius:
            raise ValueError(
                f"BrakingFormulation: a_brake + epsilon = {need:.3g} m/s² exceeds the radius "
                f"{self.inscribed_radius:.3g} m/s² of the ball the thrust-vector set contains "
                f"(tilt {self.thrust_set.max_tilt_deg}°, floor {self.thrust_set.floor_fraction} g)"
                "; lower them or widen the set"
            )
        self.pairs = pairs if pairs is not None and pairs.count else None
        others = 0 if self.pairs is None else self.pairs.count
        if not (isinstance(fleet_index, int | np.integer) and 0 <= fleet_index <= others):
            raise ValueError(
                f"BrakingFormulation: fleet_index must be an integer in [0, {others}], got "
                f"{fleet_index!r}"
            )
        self.fleet_index = int(fleet_index)
        fleet = 0 if self.pairs is None else others + 1
        self.num_x2, self.num_u2, self.num_decision = 18 + 6 * fleet, 4, 3
        # a fleet's vehicles keep a speed limit too (speed_limit_rows): the last row
        self.speed_limit = float(self.gains.fleet_speed_limit) if others else 0.0
        self.num_rows = barrier.num_rows + others + (1 if self.speed_limit else 0)
        self.initial_memory = np.zeros(self.memory_size)
        m, g = params.mass, params.gravity
        self._m, self._g = m, g
        self._J = np.asarray(params.J, dtype=float)
        self._Jinv = np.linalg.inv(self._J)
        self._f_lo = max(self.thrust_set.floor_fraction, self.gains.thrust_floor) * m * g
        self._f_hi = self.thrust_set.thrust_fraction * params.max_thrust
        # the rotor box ω²_lo ≤ mixer⁻¹ (f, M) ≤ ω²_max, for the saturation-aware moments
        self._Minv = np.linalg.inv(mixer_matrix(params))
        self._w2_lo = self.thrust_set.floor_fraction * params.hover_omega2
        self._w2_hi = params.omega2_max
        gn = self.gains
        self._rise, self._fall = self.period / gn.t_in, self.period / gn.t_out
        self._max_step = gn.target_rate * self.period
        # the escalation's step per tick (0: off)
        self._esc = self.period / gn.escalation_time if gn.escalation_time else 0.0
        # the observer's low-pass weight per tick (0: off)
        self._obs = 1.0 - math.exp(-self.period / gn.disturbance_tau) if gn.disturbance_tau else 0.0
        # the feed-forward command's low-pass weight per tick (1: unfiltered)
        self._ff = 1.0 - math.exp(-self.period / gn.feedforward_tau) if gn.feedforward_tau else 1.0
        self._mix = np.asarray(mixer_matrix(params), dtype=float)
        self._cos_env = math.cos(math.radians(gn.tilt_envelope_deg))
        self._cos_tilt = math.cos(math.radians(self.thrust_set.max_tilt_deg))
        self._now = 0.0  # the time of the rows (rows())
        #: the last backup check's status (:mod:`tcbf_drake.safety.backup`; 0: verified or off)
        self.backup_status = 0

    @property
    def epsilon(self) -> float:
        return self.barrier.epsilon

    # -- the protocol of TcbfFilter ---------------------------------------------------------
    @property
    def time_varying(self) -> bool:
        """Whether the rows depend on time (a moving obstacle): the filter passes ``t``."""
        return self.barrier.time_varying

    def rows(self, x2, t=None):
        """``(A, b, b1)`` (B3) at ``(p, v) = Π(x2) = x2[0:6]`` and time ``t`` [s] (the moving
        obstacles' time; ``None``: the time of the last call that gave one, so that the
        tick's later calls, :meth:`realise` and :meth:`neutral_nominal`, see the same rows)."""
        if t is None:
            t = self._now
        else:
            self._now = float(t)
        A, b, b1 = self.barrier.rows(x2[0:3], x2[3:6], t=t)
        if self.pairs is None:
            return A, b, b1
        fleet = np.asarray(x2[18:], dtype=float).reshape(-1, 6)
        others = np.delete(fleet, self.fleet_index, axis=0)
        Ap, bp, b1p = self.pairs.rows(x2[0:3], x2[3:6], others[:, 0:3], others[:, 3:6])
        if self.speed_limit:
            bar = self.barrier
            Av, bv, b1v = speed_limit_rows(
                x2[3:6], self.speed_limit, a_brake=bar.a_brake, k=bar.k, epsilon=bar.epsilon
            )
            Ap, bp, b1p = np.vstack([Ap, Av]), np.concatenate([bp, bv]), np.concatenate([b1p, b1v])
        return np.vstack([A, Ap]), np.concatenate([b, bp]), np.concatenate([b1, b1p])

    def nominal(self, x2, u_nom, a_nom=None):
        """The hint ``a_nom`` if given (finite), else the intent read off ``u_nom``."""
        if a_nom is not None and np.isfinite(np.sum(a_nom)):
            return np.asarray(a_nom, dtype=float)
        return self.intent(x2, u_nom)

    def intent(self, x2, u_nom):
        """``(f_nom/m) b̂3 − g e3`` with ``b̂3`` the body axis predicted ``τ`` ahead (module
        docstring), its tilt clamped to the thrust set's."""
        R = x2[6:15].reshape(3, 3)
        Om = x2[15:18]
        tau = self.gains.intent_horizon
        dOm = self._Jinv @ (np.asarray(u_nom[1:4], dtype=float) - np.cross(Om, self._J @ Om))
        th = tau * Om + (0.5 * tau * tau) * dOm
        b = R @ np.array([th[1], -th[0], 1.0])
        b /= np.linalg.norm(b)
        if b[2] < self._cos_tilt:  # clamp the tilt (keeps the target inside the cone)
            hz = math.hypot(b[0], b[1])
            st = math.sqrt(1.0 - self._cos_tilt**2)
            b = np.array([b[0] / hz * st, b[1] / hz * st, self._cos_tilt]) if hz > 0 else b
        a = (float(u_nom[0]) / self._m) * b
        a[2] -= self._g
        return a

    def adjust_nominal(self, x2, a_nom, A, b, a_in=None, u_nom=None, memory=None):
        """The QP's target on a tick where ``a_nom`` violates a row: the deadlock-breaking push
        on those rows, pulled toward the acceleration realisable now, and moved from the
        previous tick's target by at most ``target_rate · Δt`` (module docstring)."""
        sigma, sense = (memory[17], memory[18]) if memory is not None else (0.0, 0.0)
        target = self._push(x2, a_nom, A, b, float(sigma), float(sense))
        beta = self.gains.realisable_weight
        if beta and u_nom is not None:
            now = (float(u_nom[0]) / self._m) * x2[[8, 11, 14]]
            now[2] -= self._g
            if memory is not None:
                now += self.compensation(self.observe(x2, memory))
            target = (target + beta * now) / (1.0 + beta)
        if memory is not None and self._max_step > 0.0:
            prev = np.asarray(memory[1:4], dtype=float)
            step = target - prev
            n = math.sqrt(float(step @ step))
            if n > self._max_step:
                target = prev + step * (self._max_step / n)
        return target

    def _push(self, x2, a_nom, A, b, sigma=0.0, sense=0.0):
        gn = self.gains
        kappa = gn.circulation
        if not kappa:
            return a_nom
        # the obstacles' push, or once stuck (σ ≥ 1) the escape along them in the sense `sense`
        n = self.barrier.num_rows
        if self._esc and sense:  # escalated
            a_nom = self._escape_nominal(a_nom)
            if sigma >= 1.0:
                a = self._roundabout(a_nom, x2[3:6], A[:n], self.escalation_rows(b), sense)
            else:
                a = push_on_violated_rows(a_nom, x2[3:6], A[:n], b[:n], 1.0, kappa)
        else:
            a = push_on_violated_rows(a_nom, x2[3:6], A[:n], b[:n], 1.0, kappa)
        if self.pairs is None:
            return a
        m = n + self.pairs.count  # the pairs' roundabout (not on the speed limit's row, the last)
        slide, release = self.gains.pair_slide_speed, self.gains.pair_release_speed
        pair = push_on_violated_rows(a_nom, x2[3:6], A[n:m], b[n:m], 1.0, kappa, slide, release)
        return a + pair - a_nom

    def error_of(self, x2, u2, a, d_hat=None) -> float:
        """``‖e_a‖ = ‖(f/m) R e3 − g e3 + d̂ − a‖`` [m/s²] (``d̂``: the compensated estimate,
        default 0)."""
        fm = float(u2[0]) / self._m
        e = fm * x2[[8, 11, 14]] - np.asarray(a, dtype=float)
        e[2] -= self._g
        if d_hat is not None:
            e += d_hat
        return float(math.sqrt(e @ e))

    # -- the disturbance observer ------------------------------------------------------------
    def observe(self, x2, memory):
        """The observer's estimate ``d̂`` [m/s²] after this tick's measurement (module
        docstring): ``d̂ ← d̂ + a_d (r − d̂)`` with the residual
        ``r = (v − v_prev)/Δt − ((f_prev/m) ½(b̂3,prev + b̂3) − g e3)``, ``a_d = 1 − e^{−Δt/τ_d}``;
        unchanged on the first tick, with the observer off, or where ``r`` is not finite."""
        d = np.array(memory[14:17], dtype=float)
        f_prev = float(memory[13])
        if not (self._obs and f_prev > 0.0):
            return d
        bz = 0.5 * (np.asarray(memory[10:13], dtype=float) + x2[[8, 11, 14]])
        r = (x2[3:6] - np.asarray(memory[7:10], dtype=float)) / self.period - (
            f_prev / self._m
        ) * bz
        r[2] += self._g
        new = d + self._obs * (r - d)
        return new if math.isfinite(float(new.sum())) else d

    def compensation(self, d):
        """``d̂`` capped at ``disturbance_cap`` in norm: what the realisation cancels."""
        n = math.sqrt(float(d @ d))
        cap = self.gains.disturbance_cap
        return d * (cap / n) if n > cap else d

    def realised_thrust(self, u) -> float:
        """The thrust ``k_f Σ ω²`` [N] the mixer realises for ``u = (f, M)``: ``ω² = mixer⁻¹ u``
        clipped to ``[0, ω²_max]`` as the mixer does (what the observer's model uses)."""
        with np.errstate(all="ignore"):
            w2 = np.clip(self._Minv @ np.asarray(u, dtype=float), 0.0, self._w2_hi)
            f = float(self._mix[0] @ w2)
        return f if math.isfinite(f) else 0.0  # 0: the observer skips its next tick

    def escalation_rows(self, b):
        """The obstacles' ``b[:num_rows]`` as the escalation sees them: the world box's faces
        (the floor and, with ``bounds.keep_inside``, the other five) relaxed to ``−∞``. A wall
        has no way around: a nominal pushing into it is not stuck (the QP's projection slides
        the vehicle along it, toward the nominal's side), and the roundabout does not turn on
        it. Measured: with the faces in, a vehicle that had escaped a wedge of two spheres
        (campaign ``world_0021``, the LQR) was slid by the roundabout, whose sense had been
        chosen at the spheres, along the wall ``x = 10`` away from its goal into the box's
        corner, and stood there (docs/obstacles.md)."""
        bar = self.barrier
        out = np.array(b[: bar.num_rows], dtype=float)
        out[bar.num_spheres : bar.num_spheres + len(bar.offsets)] = -np.inf
        return out

    def _escape_nominal(self, a_nom):
        """``a_nom`` cut to the braking budget ``‖a_nom‖ ≤ a_b`` (an escalated tick's)."""
        na = math.sqrt(float(a_nom @ a_nom))
        return a_nom * (self.barrier.a_brake / na) if na > self.barrier.a_brake else a_nom

    def _roundabout(self, a_nom, v, A, b, sense):
        """The escalated push: the roundabout on the rows ``A a ≥ b`` that ``a_nom`` violates
        at ``escalation_slide`` in the sense ``sense`` (±1)."""
        gn = self.gains
        return push_on_violated_rows(
            a_nom, v, A, b, 1.0, gn.circulation, gn.escalation_slide, 0.0, sense
        )

    def escalation_sense(self, a_nom, v, A, b) -> float:
        """The roundabout's sense when the push escalates (module docstring, "Deadlock
        breaking"): +1 (counter-clockwise seen from above) or −1, the one whose target (the
        roundabout on ``a_nom`` cut to ``a_b``) violates the obstacles' rows ``A a ≥ b`` the
        less, summed over the rows as distances ``(b_i − A_i a)/‖A_i‖``; +1 on a tie (to a
        relative 1e-9, so that rounding does not pick the sense). In a
        wedge between two obstacles the counter-clockwise roundabout of one may run into the
        other: the sense that the rows admit is the way out."""
        wp = self._escape_nominal(np.asarray(a_nom, dtype=float))
        norms = np.sqrt(np.einsum("ij,ij->i", A, A))
        worse = []
        for sense in (1.0, -1.0):
            r = b - A @ self._roundabout(wp, v, A, b, sense)
            keep = (r > 0.0) & (norms > 0.0)
            worse.append(float(np.sum(r[keep] / norms[keep])))
        return -1.0 if worse[1] < worse[0] - 1e-9 * (1.0 + worse[0]) else 1.0

    def escalation(self, sigma, sense, rows_met, x2, a_nom, A, b) -> tuple[float, float]:
        """``(σ, sense)`` after this tick (module docstring, "Deadlock breaking"). The stuck
        measure ``σ ∈ [0, 2]`` rises by ``Δt/escalation_time`` on a tick where ``a_nom``
        violates an obstacle's row (``rows_met`` false) and the vehicle's progress along it,
        ``v·a_nom/‖a_nom‖``, is below ``escalation_speed``, and falls by as much on a tick with
        progress; on a tick where ``a_nom`` meets the rows it drops below 1 too (no roundabout
        once the nominal is compatible again). ``sense`` (±1; 0: not escalated) is chosen
        (:meth:`escalation_sense` on the obstacles' rows ``A a ≥ b``) on each tick ``σ`` reaches
        1 and kept until ``σ`` is back at 0. ``(0, 0)`` with the escalation off."""
        if not self._esc:
            return 0.0, 0.0
        prev = sigma
        if rows_met:
            sigma = max(0.0, min(sigma, 1.0) - self._esc)
        else:
            na = math.sqrt(float(a_nom @ a_nom))
            v = x2[3:6]
            progress = float(v @ a_nom) / na if na > 0.0 else math.sqrt(float(v @ v))
            if progress < self.gains.escalation_speed:
                sigma = min(2.0, sigma + self._esc)
            else:
                sigma = max(0.0, sigma - self._esc)
        if sigma <= 0.0:
            return 0.0, 0.0
        if sigma >= 1.0 and (not sense or prev < 1.0):
            sense = self.escalation_sense(a_nom, x2[3:6], A, b)
        return sigma, float(sense)

    def _memory(self, lam, target, a, x2, u, d, sigma, sense):
        """The 19 numbers a tick leaves to the next: ``[λ, target (3), a_ff (3: the low-passed
        command of the feed-forward), v (3), b̂3 (3: R e3), f_real (1: the thrust the mixer
        realises for u, 0 = none), d̂ (3: the disturbance estimate), σ (1: the push's
        escalation), the roundabout's sense (1: ±1 from σ = 1 until σ = 0, else 0)]``."""
        return np.concatenate(
            [[lam], target, a, x2[3:6], x2[[8, 11, 14]], [self.realised_thrust(u)], d,
             [sigma, sense]]
        )  # fmt: skip

    def realise(self, x2, u_nom, a_nom, a):
        """``(u_own, ‖e_a‖)``: the owned realisation of ``a`` alone (no blend, no memory)."""
        A, b, _ = self.rows(x2)
        u = self.own_input(x2, a, A, b)
        return u, self.error_of(x2, u, a)

    def neutral_nominal(self, x2, a):
        """A nominal consistent with ``a`` when the real one is unusable: the owned input."""
        A, b, _ = self.rows(x2)
        return self.own_input(x2, a, A, b)

    def kernel_tick_data(self):
        """``("braking", data)`` for :func:`tcbf_drake.safety.braking_tick.braking_tick` (the
        filter's compiled whole tick, a fleet's pair rows and speed limit included); ``None``
        for a fleet's vehicle with the broad phase on (the general path)."""
        bar, gn = self.barrier, self.gains
        pairs = NO_PAIRS
        if self.pairs is not None:
            if bar.reach_accel > 0.0:
                return None
            q = self.pairs
            pairs = (self.fleet_index, q.separation, q.a_pair, q.k, q.epsilon, q.sigma,
                     q.reaction, self.speed_limit, float(gn.pair_slide_speed),
                     float(gn.pair_release_speed))  # fmt: skip
        return "braking", {
            "rows": (
                np.ascontiguousarray(bar.centers, dtype=float),
                np.ascontiguousarray(bar.radii, dtype=float),
                np.ascontiguousarray(bar.normals, dtype=float).reshape(-1, 3),
                np.ascontiguousarray(bar.offsets, dtype=float),
                *bar.shapes.kernel_data(),
                *(NO_GRID if bar.grid is None else bar.grid.kernel_data()),
                bar.reach_accel,
                bar.obstacle_speed,
                bar.a_brake,
                bar.k,
                bar.epsilon,
                bar.sigma,
                bar.reaction,
                *pairs,
            ),
            "target": (
                float(gn.circulation),
                float(gn.realisable_weight),
                self._max_step,
                self._esc,
                float(gn.escalation_speed),
                float(gn.escalation_slide),
            ),
            "own": (
                self._m,
                self._g,
                np.ascontiguousarray(self._J),
                np.ascontiguousarray(self._Jinv),
                float(gn.k_R),
                float(gn.k_Omega),
                float(gn.feedforward_rate),
                float(self._ff),
                self.period,
                self._f_lo,
                self._f_hi,
                self._rise,
                self._fall,
                float(gn.intent_horizon),
                self._cos_tilt,
                self._cos_env,
                float(gn.rate_envelope),
                float(gn.k_envelope),
                np.ascontiguousarray(self._Minv),
                float(self._w2_lo),
                float(self._w2_hi),
                float(self._obs),
                float(gn.disturbance_cap),
                float(self.params.max_thrust),
                np.ascontiguousarray(self._mix[0]),
                THRUST_ROW_COSINE,
                float(gn.backup_horizon),
                float(gn.backup_brake),
                float(gn.backup_gain),
                np.ascontiguousarray(self._mix),
            ),
        }

    # -- the owned realisation --------------------------------------------------------------
    def thrust_limit(self, dc) -> float:
        """The owned realisation's largest thrust [N]: the QP set's ceiling plus the
        compensation, ``min(f_max, f_hi + m ‖d̂‖)``."""
        return min(self.params.max_thrust, self._f_hi + self._m * math.sqrt(float(dc @ dc)))

    def smoothed_command(self, a, a_prev):
        """The feed-forward's low-passed command ``a_ff ← a_ff + (1 − e^{−Δt/τ_ff}) (a − a_ff)``
        (``a_prev``: the previous ``a_ff``, kept in the memory)."""
        a_prev = np.asarray(a_prev, dtype=float)
        return a_prev + self._ff * (np.asarray(a, dtype=float) - a_prev)

    def own_input(self, x2, a, A, b, a_prev=None, dc=None):
        """``(f_own, M_own)`` realising ``a`` (module docstring); ``a_prev``: the previous tick's
        low-passed command (:meth:`smoothed_command`), for the desired rate ``Ω_d`` (finite
        difference of ``R_d``'s body z axis along the low-passed command);
        ``dc``: the compensated disturbance (:meth:`compensation`; default 0)."""
        a = np.asarray(a, dtype=float)
        dc = np.zeros(3) if dc is None else np.asarray(dc, dtype=float)
        w = a - dc
        w[2] += self._g
        b3 = x2[[8, 11, 14]]
        f = self._m * float(w @ b3)
        # the realised rows on f, (f/m)(A_i·b3) + A_i·d̂ ≥ b_i + g A_iz, for the rows the thrust
        # axis acts on (A_i·b3 ≥ cos 70° ‖A_i‖): the thrust that meets them at this tick
        c = A @ b3
        need = b + self._g * A[:, 2] - A @ dc
        act = c >= THRUST_ROW_COSINE * np.sqrt(np.einsum("ij,ij->i", A, A)) + 1e-12
        lo = self._f_lo
        if act.any():
            lo = max(lo, float((self._m * need[act] / c[act]).max()))
        f = min(max(f, lo), self.thrust_limit(dc))
        r = x2[6:15]
        cols = ((r[0], r[3], r[6]), (r[1], r[4], r[7]), (r[2], r[5], r[8]))
        psi = math.atan2(r[3], r[0])
        eR = np.array(_e_R(cols, w.tolist(), math.cos(psi), math.sin(psi)))
        Om = x2[15:18]
        gn = self.gains
        eW = Om
        cap = gn.feedforward_rate
        if a_prev is not None and cap > 0.0:
            wp = np.asarray(a_prev, dtype=float) - dc
            wp[2] += self._g
            wf = self.smoothed_command(a, a_prev) - dc
            wf[2] += self._g
            nw, npv = math.sqrt(float(wf @ wf)), math.sqrt(float(wp @ wp))
            if nw > 0.0 and npv > 0.0:  # ω_d = z_d,prev × z_d / Δt (world), in the body frame
                omega = np.cross(wp / npv, wf / nw) / self.period
                no = math.sqrt(float(omega @ omega))
                if no > cap:
                    omega *= cap / no
                eW = Om - x2[6:15].reshape(3, 3).T @ omega
        M = self._J @ (-gn.k_R * eR - gn.k_Omega * eW) + np.cross(Om, self._J @ Om)
        return np.array([f, M[0], M[1], M[2]])

    def envelope_rows(self, x2):
        """``(C, d)``: the attitude envelope's rows ``C M ≥ d`` (module docstring;
        :func:`~tcbf_drake.safety.formulations.attitude_envelope_rows`)."""
        gn = self.gains
        return attitude_envelope_rows(
            x2, self._J, self._Jinv, self._cos_env, gn.rate_envelope, gn.k_envelope
        )[:2]

    def finish(self, x2, u_nom, a_nom, a, rows_met, memory, A, b, target=None):
        """The tick's applied input from the QP's ``a`` (module docstring).

        Args:
            u_nom: the (finite) nominal input.  a_nom: the nominal decision.  a: the QP's
            solution.  rows_met: ``a_nom`` met every row (so ``a = a_nom``).  memory: the
            previous tick's 19 numbers (:meth:`_memory`).  A, b: the tick's rows.  target: the
            QP's target this tick (``None``: ``a_nom``).

        Returns:
            ``(u2, ‖e_a‖, memory, passed)``; ``passed``: ``u2`` is ``u_nom`` bit for bit.
        """
        lam = float(memory[0])
        n = self.barrier.num_rows  # the obstacles' rows (not a fleet's pair rows)
        b_esc = self.escalation_rows(b) if self._esc else b[:n]
        met = rows_met or not _turns(a_nom, A[:n], b_esc)
        if not met and self.pairs is not None:  # held by another vehicle: the pairs' business
            m = n + self.pairs.count
            met = bool(np.any(A[n:m] @ a_nom < b[n:m]))
        sigma, sense = self.escalation(
            float(memory[17]),
            float(memory[18]),
            met,
            x2,
            a_nom,
            A[:n],
            b_esc,
        )
        a = np.asarray(a, dtype=float)
        dh = self.observe(x2, memory)
        dc = self.compensation(dh)
        engaged = not rows_met
        if not engaged and len(b):
            b3 = x2[[8, 11, 14]]
            now = (float(u_nom[0]) / self._m) * b3 + dc
            now[2] -= self._g
            engaged = float((b - A @ now).max()) > 0.0
        C, d = self.envelope_rows(x2)
        M_nom = np.asarray(u_nom[1:4], dtype=float)
        if not engaged:
            engaged = float((d - C @ M_nom).max()) > 0.0
        tgt = a_nom if target is None else target
        if not engaged and lam <= 0.0:
            ub = self.backup_guard(x2, u_nom, dc)
            if ub is None:
                mem = self._memory(0.0, a_nom, a, x2, u_nom, dh, sigma, sense)
                return u_nom.copy(), self.error_of(x2, u_nom, a, dc), mem, True
            mem = self._memory(1.0, tgt, a, x2, ub, dh, sigma, sense)
            return ub, self.error_of(x2, ub, a, dc), mem, False
        a_prev = np.asarray(memory[4:7], dtype=float) if lam > 0.0 else None
        lam = min(1.0, lam + self._rise) if engaged else max(0.0, lam - self._fall)
        f_hi = self.thrust_limit(dc)
        own = self.own_input(x2, a, A, b, a_prev, dc)
        u = self.fit_rotor_box((1.0 - lam) * u_nom + lam * own, f_hi)
        if float((d - C @ u[1:4]).max()) > 0.0:  # the envelope, inside the rotor box at f
            Cb = np.vstack([C, self._Minv[:, 1:], -self._Minv[:, 1:]])
            # at f, and else at the hover thrust (module docstring: moment room)
            for f in (u[0], min(max(u[0], self._m * self._g), f_hi)):
                base = self._Minv[:, 0] * f
                db = np.concatenate([d, self._w2_lo - base, base - self._w2_hi])
                Mp, status = ldp.project(u[1:4], Cb, db)
                if status == ldp.OK and np.all(np.isfinite(Mp)):
                    u[0], u[1:4] = f, Mp
                    break
        a_ff = a if a_prev is None else self.smoothed_command(a, a_prev)
        ub = self.backup_guard(x2, u, dc)
        if ub is not None:
            u, lam = ub, 1.0
        mem = self._memory(lam, tgt, a_ff, x2, u, dh, sigma, sense)
        return u, self.error_of(x2, u, a, dc), mem, False

    def backup_guard(self, x2, u, dc):
        """``None`` when ``u`` is to be applied (verified by the backup check, the check off, or
        a state the check cannot vouch for), else the backup law's input ``π_b(x2)`` to apply
        instead (:mod:`tcbf_drake.safety.backup`: ``u`` refused and the backup verified)."""
        gn = self.gains
        if not gn.backup_horizon:
            return None
        bar = self.barrier
        x = np.ascontiguousarray(x2[:18], dtype=float)
        dc = np.asarray(dc, dtype=float)
        args = (self._now, self.period, float(gn.backup_horizon), dc, float(gn.backup_brake),
                float(gn.backup_gain), self._m, self._g, self._J, self._Jinv, float(gn.k_R),
                float(gn.k_Omega), self._f_lo, self._f_hi, self._mix, self._Minv,
                float(self._w2_lo), float(self._w2_hi), float(self.params.omega2_max),
                np.ascontiguousarray(bar.centers, dtype=float).reshape(-1, 3),
                np.ascontiguousarray(bar.radii, dtype=float),
                np.ascontiguousarray(bar.normals, dtype=float).reshape(-1, 3),
                np.ascontiguousarray(bar.offsets, dtype=float), *bar.shapes.kernel_data(),
                np.zeros((0, 18)))  # fmt: skip
        status = backup.backup_rollout(x, np.asarray(u, dtype=float), *args)[0]
        self.backup_status = int(status)
        if status == backup.VERIFIED:
            return None
        ub = np.empty(4)
        backup.backup_input(x, dc, float(gn.backup_brake), float(gn.backup_gain), self._m,
                            self._g, self._J, float(gn.k_R), float(gn.k_Omega), self._f_lo,
                            self._f_hi, self._Minv, float(self._w2_lo), float(self._w2_hi),
                            ub)  # fmt: skip
        if backup.backup_rollout(x, ub, *args)[0] != backup.VERIFIED:
            self.backup_status = backup.UNRECOVERABLE
            return None  # neither is verified: the filter's own input, not the backup's
        return ub

    def fit_rotor_box(self, u, f_hi=None):
        """``u`` fitted into the rotor box ``[ω²_lo, ω²_max]`` with the priorities of a mixer
        that keeps the attitude: the thrust clipped to ``[f_lo, f_hi]``; then the yaw moment
        scaled by the largest ``s_z ∈ [0, 1]`` that fits; if roll and pitch
        alone still do not fit, they are scaled too (``M_z = 0``). So the mixer never clips
        the owned input into a thrust or a roll it was not asked for (at low thrust the box
        leaves little moment authority, and yaw, through the rotor drag, costs the most;
        measured: scaling all three moments together let a yaw command starve roll and pitch,
        and the vehicle tilted past 90°; raising the thrust for moment room instead kept the
        vehicle from descending under an overhang). ``f_hi``: the thrust's upper end (default
        the QP set's ceiling; :meth:`thrust_limit` with the compensation)."""
        Minv, lo, hi = self._Minv, self._w2_lo, self._w2_hi
        f = min(max(float(u[0]), self._f_lo), self._f_hi if f_hi is None else f_hi)
        dxy = Minv[:, 1] * u[1] + Minv[:, 2] * u[2]  # ω² of roll and pitch per rotor
        base = Minv[:, 0] * f
        dz = Minv[:, 3] * u[3]
        s_xy = _fit_scale(base, dxy, lo, hi)
        if s_xy < 1.0:  # roll and pitch alone do not fit: scale them, no yaw
            return np.array([f, s_xy * u[1], s_xy * u[2], 0.0])
        s_z = _fit_scale(base + dxy, dz, lo, hi)
        return np.array([f, u[1], u[2], s_z * u[3]])
