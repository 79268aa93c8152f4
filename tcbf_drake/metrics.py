"""Typed results of a flight: :class:`FlightMetrics` (what ``metrics.json``, the summary table
and the campaign's columns are made of) and :class:`FlightLogs` (the logged signals, with
names and units, as saved in ``signals.npz``).

Definitions (the same in README, "Metrics"): every clearance is measured from the logged
positions ``p(t)`` at the control rate, to every obstacle ``i`` with centre ``c_i`` and radius
``r_i``; the body radius is ``r_B``, the inflated radius ``ρ_i = r_i + r_B + filter.margin``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np

from tcbf_drake.quadrotor import state as qs

GOAL_TOLERANCE = 0.2  # [m] "reached the goal"
#: [rad/s] body rates beyond this are a loss of control (a flight is then unsafe): about the
#: range of the gyroscopes of vehicles of this class (2000 °/s), far above any rate a tracking
#: flight needs (the shipped flights stay below 10 rad/s).
LOSS_OF_CONTROL_RATE = 35.0
#: [deg] tilt beyond this is a loss of control (the thrust points below the horizon).
LOSS_OF_CONTROL_TILT_DEG = 90.0
INTERVENTION_EPS = 1e-9  # [input units] "the filter changed the input"


def clearances(
    scenario, params, positions, times=None, shapes=None
) -> tuple[np.ndarray, np.ndarray]:
    """``(true, inflated)``, each (K, N): the body sphere's clearance ``sd_i(p_k) − r_B`` and
    the inflated one ``sd_i(p_k) − r_B − margin`` for positions (K, 3) at ``times`` (K,; the
    moving obstacles' time, default 0) and the scenario's N obstacles (one column of +inf
    without any); ``sd_i`` is the signed distance to the true, un-inflated obstacle: the
    static spheres first (``‖p − c_i‖ − r_i``), then the other shapes
    (:meth:`~tcbf_drake.scenario.Scenario.shape_set`, the distances checked against Drake's
    ``ComputeSignedDistanceToPoint`` in tests/test_shapes.py; ``shapes``: that set inflated by
    the body radius, when the caller has it)."""
    p = np.asarray(positions, dtype=float).reshape(-1, 3)
    true, infl = [], []
    if len(scenario.centers):
        dist = np.linalg.norm(p[:, None, :] - scenario.centers[None, :, :], axis=2)
        true.append(dist - scenario.radii[None, :] - params.body_radius)
        infl.append(dist - scenario.inflated_radii(params)[None, :])
    if shapes is None:
        shapes = scenario.shape_set(params.body_radius)
    if len(shapes):
        sd = shapes.distances(p, np.zeros(len(p)) if times is None else times)
        true.append(sd)
        infl.append(sd - scenario.filter.margin)
    if not true:
        inf = np.full((len(p), 1), np.inf)
        return inf, inf.copy()
    return np.hstack(true), np.hstack(infl)


def min_clearances(scenario, params, positions, times=None, chunk: int = 500_000):
    """``(true, inflated)``, each (K,): the smallest clearance over the obstacles of
    :func:`clearances` at each position, computed in chunks of about ``chunk`` numbers so that
    a flight among thousands of obstacles needs megabytes, not a (K, N) matrix."""
    p = np.asarray(positions, dtype=float).reshape(-1, 3)
    n = max(1, len(scenario.centers) + len(scenario.shape_indices))
    step = max(1, chunk // n)
    true, infl = np.empty(len(p)), np.empty(len(p))
    times = None if times is None else np.asarray(times, dtype=float)
    shapes = scenario.shape_set(params.body_radius)  # once: 10 000 shapes take 0.5 s to build
    for k in range(0, len(p), step):
        sl = slice(k, k + step)
        a, b = clearances(scenario, params, p[sl], None if times is None else times[sl], shapes)
        true[sl], infl[sl] = a.min(axis=1), b.min(axis=1)
    return true, infl


@dataclass(frozen=True)
class FlightMetrics:
    """The metrics of one flight (one RUN record of ``metrics.json``).

    Attributes:
        safe: the flight touched nothing and kept control: not ``collided``, no ground
            contact (``min_ground_clearance ≥ 0``), never ``out_of_bounds``, tilt never beyond
            :data:`LOSS_OF_CONTROL_TILT_DEG` and ``‖Ω‖`` never beyond
            :data:`LOSS_OF_CONTROL_RATE`. Campaigns and benchmarks count unsafe flights by it.
        unsafe_reason: ``""`` when ``safe``, else the reasons, comma-separated, from
            ``obstacle``, ``ground``, ``out_of_bounds``, ``lost_control``.
        collided: some ``‖p − c_i‖ − r_i − r_B < 0`` (the body sphere entered an obstacle;
            obstacles only: the ground is ``min_ground_clearance``).
        min_ground_clearance: [m] ``min_t (p_z − r_B − bounds.lower[2])``: the body sphere's
            height above the ground; < 0 is a ground contact.
        max_rate: [rad/s] ``max_t ‖Ω‖``.
        out_of_bounds: ``p`` left the scenario's bounds box at some time.
        below_ground: ``p_z`` went below ``bounds.lower[2]`` (the ground).
        max_tilt_deg: [deg] the largest angle between the body z axis and the world z axis.
        min_clearance_true: [m] ``min_t min_i (‖p − c_i‖ − r_i − r_B)``; < 0 is a collision.
        min_clearance_inflated: [m] ``min_t min_i (‖p − c_i‖ − ρ_i)``: the set the filter
            enforces; < 0 eats into the filter margin, not (yet) into the obstacle.
        min_b2: [m²/s] ``min_t min_i b2,i(x2)``, the paper's transferred barrier, eq. (8) (on
            the paper's exponential CBF: under another formulation it may dip below 0 while the
            barrier that formulation keeps does not; see ``min_kept_barrier``).
        min_kept_barrier: ``min_t`` of the filter's ``min_b2`` output, the barrier its
            formulation keeps (braking: ``b1∘Π`` [m]; acceleration, paper: ``b2`` [m²/s];
            backstep: the minimum over the spheres' ``b3`` [m²/s²], the floor row's ``ψ1``
            [m/s] and the attitude envelope's ``h_θ`` (≤ 1 − cos θ_env) and ``h_Ω`` [rad²/s²],
            so mixed units: read the per-row ``b2`` log for which); NaN without the filter.
        reached_goal: ``‖p(T) − goal‖ ≤`` :data:`GOAL_TOLERANCE` at the end ``T``.
        final_goal_error: [m] ``‖p(T) − goal‖``.
        max_intervention: [input units: N and N m mixed] ``max_t ‖u_applied − u_nom‖``.
        intervention_fraction: share of ticks with ``‖u_applied − u_nom‖ >``
            :data:`INTERVENTION_EPS`.
        qp_failures: ticks on which the filter fell back (status 2, no QP solution).
        slack_ticks: ticks solved with slack (status 1).
        slack_max: [m²/s², the rows' units] the largest slack.
        active_rows_max: the most barrier rows active at one tick.
        active_fraction: share of ticks with at least one active row.
        rotor_saturation_fraction: share of ticks with a rotor clipped by the mixer (a filtered
            flight's filter puts its output inside the rotor box itself, its ``input_box``, so
            a command it clipped is counted in ``intervention``, not here).
        so3_error_max: ``max_t ‖RᵀR − I‖_F`` (integration drift of the attitude).
        sim_time: [s] simulated time.
        wall_time: [s] wall-clock time of the simulation (not planning, not writing).
        real_time_factor: ``sim_time / wall_time``.
        filtered: whether the tCBF filter was in the loop.
        certificate_violated_ticks: control ticks at which the disturbance monitor's estimate
            ``‖d̂‖`` [m/s²] exceeded the bound the certificate assumed (``disturbances.bound``
            plus ``monitor_floor``); 0 without a ``disturbances`` section.
        max_disturbance_estimate: [m/s²] ``max_t ‖d̂‖`` (0 without the monitor).
    """

    safe: bool
    unsafe_reason: str
    collided: bool
    min_ground_clearance: float
    max_rate: float
    out_of_bounds: bool
    below_ground: bool
    max_tilt_deg: float
    min_clearance_true: float
    min_clearance_inflated: float
    min_b2: float
    min_kept_barrier: float
    reached_goal: bool
    final_goal_error: float
    max_intervention: float
    intervention_fraction: float
    qp_failures: int
    slack_ticks: int
    slack_max: float
    active_rows_max: int
    active_fraction: float
    rotor_saturation_fraction: float
    so3_error_max: float
    sim_time: float
    wall_time: float
    real_time_factor: float
    filtered: bool
    certificate_violated_ticks: int = 0
    max_disturbance_estimate: float = 0.0

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """The field names, in order (the RUN record's keys, the campaign's metric columns)."""
        return tuple(f.name for f in fields(cls))

    def as_dict(self) -> dict:
        """``{name: value}`` with Python scalars (non-finite floats kept as they are)."""
        return {name: getattr(self, name) for name in self.names()}

    def to_json(self) -> tuple[dict, list[str]]:
        """``(record, notes)``: the record for strict JSON — a non-finite float becomes
        ``None`` — and one note per such value saying what it was."""
        record, notes = {}, []
        for name, value in self.as_dict().items():
            if isinstance(value, float) and not math.isfinite(value):
                record[name] = None
                notes.append(f"{name} was {value} (written as null)")
            else:
                record[name] = value
        return record, notes

    @classmethod
    def from_logs(cls, nav, logs: FlightLogs, scenario, wall_time: float) -> FlightMetrics:
        """Compute the metrics of a flight from its logs, vectorized (see the attributes)."""
        X, t = logs.state, logs.t("state")
        p = X[qs.P].T
        params = nav.params
        clear_true, clear_infl = min_clearances(scenario, params, p, t)
        if not len(scenario.centers):
            b2 = np.full(len(t), np.inf)
        else:  # the witness block's b2, logged every tick (else computed from the states)
            b2 = logs.signals.get("witness_min_b2", logs.signals.get("witness_b2"))
            b2 = nav.transfer.values(X.T) if b2 is None else b2
        interv = np.linalg.norm(logs.u_applied - logs.u_nom, axis=0)
        R = X[qs.R].T.reshape(-1, 3, 3)
        so3 = np.linalg.norm(np.einsum("kji,kjl->kil", R, R) - np.eye(3), axis=(1, 2))
        lo, hi = np.asarray(scenario.bounds.lower, float), np.asarray(scenario.bounds.upper, float)
        tilt = np.degrees(np.arccos(np.clip(X[qs.BODY_Z[2]], -1.0, 1.0)))
        final_err = float(np.linalg.norm(p[-1] - np.asarray(scenario.goal, dtype=float)))
        sim_time = float(t[-1] - t[0])
        filtered = logs.filtered
        status = logs.signals.get("status")
        collided = bool(np.min(clear_true) < 0.0)
        ground = float(np.min(p[:, 2]) - params.body_radius - lo[2])
        out = bool(np.any(p < lo[None, :]) or np.any(p > hi[None, :]))
        rate = float(np.max(np.linalg.norm(X[qs.W], axis=0)))
        lost = bool(np.max(tilt) > LOSS_OF_CONTROL_TILT_DEG or rate > LOSS_OF_CONTROL_RATE)
        reasons = [
            name
            for name, bad in (
                ("obstacle", collided),
                ("ground", ground < 0.0),
                ("out_of_bounds", out),
                ("lost_control", lost),
            )
            if bad
        ]
        return cls(
            safe=not reasons,
            unsafe_reason=",".join(reasons),
            collided=collided,
            min_ground_clearance=ground,
            max_rate=rate,
            out_of_bounds=out,
            below_ground=bool(np.any(p[:, 2] < lo[2])),
            max_tilt_deg=float(np.max(tilt)),
            min_clearance_true=float(np.min(clear_true)),
            min_clearance_inflated=float(np.min(clear_infl)),
            min_b2=float(np.min(b2)),
            min_kept_barrier=float(np.min(logs.signals["min_b2"]))
            if filtered and "min_b2" in logs.signals
            else float("nan"),
            reached_goal=bool(final_err <= GOAL_TOLERANCE),
            final_goal_error=final_err,
            max_intervention=float(np.max(interv)),
            intervention_fraction=float(np.mean(interv > INTERVENTION_EPS)),
            qp_failures=int(np.sum(status[0] >= 2)) if filtered else 0,
            slack_ticks=int(np.sum(status[0] == 1)) if filtered else 0,
            slack_max=float(np.max(logs.signals["slack"])) if filtered else 0.0,
            active_rows_max=int(np.max(logs.signals["active_rows"])) if filtered else 0,
            active_fraction=float(np.mean(logs.signals["active_rows"][0] > 0)) if filtered else 0.0,
            rotor_saturation_fraction=float(np.mean(np.any(logs.saturated > 0.5, axis=0))),
            so3_error_max=float(np.max(so3)),
            sim_time=sim_time,
            wall_time=float(wall_time),
            real_time_factor=float(sim_time / wall_time) if wall_time > 0 else float("inf"),
            filtered=bool(filtered),
            certificate_violated_ticks=int(np.sum(logs.signals["certificate_violated"] > 0.5))
            if "certificate_violated" in logs.signals
            else 0,
            max_disturbance_estimate=float(
                np.max(np.linalg.norm(logs.signals["disturbance_estimate"], axis=0))
            )
            if "disturbance_estimate" in logs.signals
            else 0.0,
        )


#: Logged signals: name -> (unit, description). Rows of a vector signal share the unit.
SIGNALS = {
    "state": ("m, m/s, 1, rad/s", "x2 = (p, v, R row-major, Ω), quadrotor/state.py"),
    "u_nom": ("N, N m", "nominal (f, M) as sampled at the control ticks"),
    "u_applied": ("N, N m", "applied (f, M): the filter's u_safe, or the held u_nom"),
    "saturated": ("1", "per rotor: 1 where the mixer clipped ω² to its limits"),
    "status": ("1", "filter stage: 0 hard QP, 1 slack, 2 fallback"),
    "slack": ("rows' units", "slack σ of stage 1"),
    "min_b2": ("m²/s", "min over rows of the barrier the formulation keeps"),
    "active_rows": ("1", "number of active barrier rows"),
    "intervention": ("N, N m", "‖u_safe − u_nom‖"),
    "b2": (
        "m²/s",
        "the barrier the formulation keeps, per obstacle (among more than 64 rows: "
        "every 0.1 s; under the broad phase, far rows report a lower bound)",
    ),
    "qp_solution": ("decision units", "the QP's decision w (a [m/s²] or (κ f, M))"),
    "realisation_error": ("decision units", "the formulation's realisation error"),
    "witness_V": ("m²/s²", "V(Π(x2), x2), the simulation function at the witness (eq. 4)"),
    "witness_b2": (
        "m²/s",
        "the paper's transferred barrier b2 per obstacle, eq. (8) (among "
        "more than 64 obstacles: every 0.1 s)",
    ),
    "witness_min_b2": (
        "m²/s",
        "min over obstacles of witness_b2, at every tick (logged "
        "instead of it among more than 64 obstacles)",
    ),
    "wind": ("m/s", "the wind velocity w = mean + gust, world frame"),
    "disturbance_estimate": ("m/s²", "the disturbance monitor's estimate d̂"),
    "certificate_violated": ("1", "1 where ‖d̂‖ exceeds the certificate's bound"),
}


@dataclass(frozen=True)
class FlightLogs:
    """The logged signals of one flight: ``signals[name]`` is a (rows, K) array sampled at
    ``times[name]`` (K,) [s]; names and units in :data:`SIGNALS`.

    ``logs["state"]`` and ``logs["state_t"]`` read a signal and its times (the keys of
    ``signals.npz``, prefixed there with the flight's label).
    """

    signals: dict[str, np.ndarray]
    times: dict[str, np.ndarray]
    filtered: bool = field(default=True)

    @property
    def state(self) -> np.ndarray:
        return self.signals["state"]

    @property
    def u_nom(self) -> np.ndarray:
        return self.signals["u_nom"]

    @property
    def u_applied(self) -> np.ndarray:
        return self.signals["u_applied"]

    @property
    def saturated(self) -> np.ndarray:
        return self.signals["saturated"]

    def t(self, name: str) -> np.ndarray:
        """The sample times [s] of signal ``name``."""
        return self.times[name]

    def __getitem__(self, key: str) -> np.ndarray:
        if key.endswith("_t") and key[:-2] in self.times:
            return self.times[key[:-2]]
        return self.signals[key]

    def __contains__(self, key: str) -> bool:
        try:
            self[key]
        except KeyError:
            return False
        return True

    def get(self, key: str, default=None):
        return self[key] if key in self else default

    def keys(self) -> list[str]:
        """The signal names, in logging order (each also readable as ``name + "_t"``, its
        sample times)."""
        return list(self.signals)

    def __iter__(self):
        return iter(self.signals)

    def __len__(self) -> int:
        return len(self.signals)

    def items(self):
        """``(name, values)`` per signal, as ``dict.items``."""
        return self.signals.items()

    def npz_items(self, label: str) -> dict[str, np.ndarray]:
        """``{"label/name": values, "label/name_t": times}`` for ``signals.npz``."""
        out = {}
        for name, values in self.signals.items():
            out[f"{label}/{name}"] = values
            out[f"{label}/{name}_t"] = self.times[name]
        return out

    def units(self) -> dict[str, str]:
        """``{name: unit}`` of the logged signals."""
        return {name: SIGNALS.get(name, ("?", ""))[0] for name in self.signals}


#: The metrics in the summary table of ``tcbf-drake fly``, in order.
SUMMARY_FIELDS = (
    "safe",
    "unsafe_reason",
    "collided",
    "min_ground_clearance",
    "out_of_bounds",
    "max_rate",
    "below_ground",
    "max_tilt_deg",
    "min_clearance_true",
    "min_clearance_inflated",
    "min_b2",
    "min_kept_barrier",
    "reached_goal",
    "final_goal_error",
    "max_intervention",
    "intervention_fraction",
    "qp_failures",
    "slack_ticks",
    "slack_max",
    "rotor_saturation_fraction",
    "so3_error_max",
    "real_time_factor",
)


#: Units of the summary's numbers (``1``: a fraction; ``kept``: the unit of the barrier the
#: formulation keeps, m for ``braking``, m²/s for ``paper`` and ``acceleration``, mixed for
#: ``backstep``; ``rows``: the rows' unit).
SUMMARY_UNITS = {
    "min_ground_clearance": "m",
    "max_rate": "rad/s",
    "max_tilt_deg": "deg",
    "min_clearance_true": "m",
    "min_clearance_inflated": "m",
    "min_b2": "m²/s",
    "min_kept_barrier": "kept",
    "final_goal_error": "m",
    "max_intervention": "N,Nm",
    "intervention_fraction": "1",
    "qp_failures": "ticks",
    "slack_ticks": "ticks",
    "slack_max": "rows",
    "rotor_saturation_fraction": "1",
    "so3_error_max": "-",
    "real_time_factor": "x",
}


def summary_table(runs: dict[str, FlightMetrics]) -> str:
    """A fixed-width table of :data:`SUMMARY_FIELDS` with their units
    (:data:`SUMMARY_UNITS`), one column per run in ``runs``."""
    names = list(runs)
    lines = [f"{'metric':28s}{'unit':>10s}" + "".join(f"{n:>14s}" for n in names)]
    for k in SUMMARY_FIELDS:
        row = f"{k:28s}{SUMMARY_UNITS.get(k, ''):>10s}"
        for n in names:
            v = getattr(runs[n], k)
            if isinstance(v, str):
                row += f"{v or '-':>14s}"
            else:
                row += f"{str(v):>14s}" if isinstance(v, bool) else f"{v:14.4g}"
        lines.append(row)
    return "\n".join(lines)


#: Below this a certified quantity counts as negative in :func:`flight_notes` (rounding).
NOTE_TOLERANCE = 1e-3

#: Formulations whose kept barrier is the paper's ``b2`` of eq. (8).
_KEEPS_PAPER_B2 = ("paper", "acceleration")


def flight_notes(m: FlightMetrics, formulation: str) -> list[str]:
    """One line per thing a user of the filtered flight ``m`` must be told: an unsafe flight,
    the certified set left (the filter's margin entered, its kept barrier below 0), ``min_b2``
    negative where the formulation does not keep the paper's ``b2`` (so it is not a failure),
    slack or fallback ticks. Empty for a flight that kept everything it certifies."""
    notes = []
    if not m.safe:
        notes.append(f"UNSAFE: the filtered flight was not safe ({m.unsafe_reason})")
    elif m.min_clearance_inflated < -NOTE_TOLERANCE:
        notes.append(
            f"note: the filtered flight entered the filter's margin by "
            f"{-m.min_clearance_inflated:.3f} m (inflated clearance), without contact"
        )
    kept = m.min_kept_barrier
    if math.isfinite(kept) and kept < -NOTE_TOLERANCE:
        notes.append(
            f"note: the barrier the {formulation} formulation keeps went negative "
            f"(min_kept_barrier {kept:.3g}): the flight left the set the filter certifies"
        )
    if m.min_b2 < -NOTE_TOLERANCE and formulation not in _KEEPS_PAPER_B2:
        notes.append(
            f"note: min_b2 ({m.min_b2:.3g} m²/s) is the paper's barrier b2 of eq. (8), which "
            f"the {formulation} formulation does not keep; min_kept_barrier is the one it keeps"
        )
    if m.slack_ticks or m.qp_failures:
        notes.append(
            f"note: the filter needed slack on {m.slack_ticks} ticks and fell back on "
            f"{m.qp_failures} (the rows could not all be met there)"
        )
    return notes


#: The filter's status per tick, as :func:`tick_status` numbers it (and the replay and the
#: figures colour it).
STATUS_NAMES = ("nominal", "active", "slack", "fallback")


def tick_status(logs: dict, eps: float = 1e-9) -> tuple[np.ndarray, np.ndarray]:
    """``(t, s)``: the filter's status per logged tick as an index into :data:`STATUS_NAMES`
    (0 nominal: ``u_safe = u_nom``; 1 active: the hard QP moved the input; 2 slack; 3
    fallback), from the ``status`` and ``intervention`` logs of a filtered flight."""
    t = np.asarray(logs["status_t"], float)
    status = np.asarray(logs["status"], float).reshape(-1)
    interv = np.asarray(logs["intervention"], float).reshape(-1)
    s = np.where(interv > eps, 1, 0)
    s = np.where(status == 1, 2, s)
    s = np.where(status >= 2, 3, s)
    return t, s.astype(int)
