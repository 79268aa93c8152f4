"""Fly a scenario: the nominal-only flight and the filtered flight on the same nominal
trajectory; metrics, logs, plots and the meshcat replay; the ``tcbf-drake fly`` command.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tcbf_drake.builder import CONTROLLERS, MakeNavigationDiagram, NominalPlan, plan_nominal
from tcbf_drake.nominal.planner import PlanningError
from tcbf_drake.quadrotor import state as qs
from tcbf_drake.safety.formulations import DEFAULT_FORMULATION, FORMULATIONS
from tcbf_drake.scenario import (
    MAX_DURATION_S,
    Scenario,
    ScenarioError,
    cut,
    default_scenario_path,
    load_scenario,
)
from tcbf_drake.simconfig import FLIGHT_SIMULATOR_CONFIG, make_simulator
from tcbf_drake.threads import single_threaded_blas

GOAL_TOLERANCE = 0.2  # [m] "reached the goal" in metrics.json
INTERVENTION_EPS = 1e-9


@dataclass
class FlightResult:
    """One simulated flight: its metrics (the RUN record of metrics.json) and its logs."""

    label: str
    metrics: dict
    logs: dict[str, np.ndarray] = field(default_factory=dict)


def _log_arrays(nav, context) -> dict[str, np.ndarray]:
    out = {}
    for name, sink in nav.loggers.items():
        log = sink.FindLog(context)
        out[f"{name}_t"] = log.sample_times().copy()
        out[name] = log.data().copy()
    return out


#: Keys of the RUN record of metrics.json, in order (see :func:`compute_metrics`).
RUN_KEYS = (
    "collided",
    "out_of_bounds",
    "below_ground",
    "max_tilt_deg",
    "min_clearance_true",
    "min_clearance_inflated",
    "min_b2",
    "reached_goal",
    "final_goal_error",
    "max_intervention",
    "intervention_fraction",
    "qp_failures",
    "slack_ticks",
    "slack_max",
    "active_rows_max",
    "active_fraction",
    "rotor_saturation_fraction",
    "so3_error_max",
    "sim_time",
    "wall_time",
    "real_time_factor",
    "filtered",
)


def compute_metrics(nav, logs, scenario: Scenario, wall_time: float, filtered: bool) -> dict:
    """The RUN record of metrics.json from the logs (see README for definitions)."""
    X = logs["state"]
    t = logs["state_t"]
    p = X[qs.P].T
    params = nav.params
    centers, radii = scenario.centers, scenario.radii
    rho = scenario.inflated_radii(params)
    if len(centers):
        dist = np.linalg.norm(p[:, None, :] - centers[None, :, :], axis=2)
        clear_true = dist - radii[None, :] - params.body_radius
        clear_infl = dist - rho[None, :]
        b2 = nav.transfer.values(X.T)
    else:
        clear_true = clear_infl = np.full((len(t), 1), np.inf)
        b2 = np.full((len(t), 1), np.inf)
    u_nom, u_app = logs["u_nom"], logs["u_applied"]
    interv = np.linalg.norm(u_app - u_nom, axis=0)
    so3 = [qs.so3_error(x) for x in X.T]
    lo, hi = np.asarray(scenario.bounds.lower, float), np.asarray(scenario.bounds.upper, float)
    out_of_bounds = bool(np.any(p < lo[None, :]) or np.any(p > hi[None, :]))
    below_ground = bool(np.any(p[:, 2] < lo[2]))  # z = bounds.lower[2] is the ground
    tilt = np.degrees(np.arccos(np.clip(X[qs.BODY_Z[2]], -1.0, 1.0)))  # angle of body z to up
    goal = np.asarray(scenario.goal, dtype=float)
    final_err = float(np.linalg.norm(p[-1] - goal))
    sim_time = float(t[-1] - t[0])
    status = logs.get("status")
    return {
        "collided": bool(np.min(clear_true) < 0.0),
        "out_of_bounds": out_of_bounds,
        "below_ground": below_ground,
        "max_tilt_deg": float(np.max(tilt)),
        "min_clearance_true": float(np.min(clear_true)),
        "min_clearance_inflated": float(np.min(clear_infl)),
        "min_b2": float(np.min(b2)),
        "reached_goal": bool(final_err <= GOAL_TOLERANCE),
        "final_goal_error": final_err,
        "max_intervention": float(np.max(interv)),
        "intervention_fraction": float(np.mean(interv > INTERVENTION_EPS)),
        "qp_failures": int(np.sum(status[0] >= 2)) if filtered else 0,
        "slack_ticks": int(np.sum(status[0] == 1)) if filtered else 0,
        "slack_max": float(np.max(logs["slack"])) if filtered else 0.0,
        "active_rows_max": int(np.max(logs["active_rows"])) if filtered else 0,
        "active_fraction": float(np.mean(logs["active_rows"][0] > 0)) if filtered else 0.0,
        "rotor_saturation_fraction": float(np.mean(np.any(logs["saturated"] > 0.5, axis=0))),
        "so3_error_max": float(np.max(so3)),
        "sim_time": sim_time,
        "wall_time": float(wall_time),
        "real_time_factor": float(sim_time / wall_time) if wall_time > 0 else float("inf"),
        "filtered": bool(filtered),
    }


def fly(
    scenario: Scenario,
    *,
    use_filter: bool = True,
    controller="se3",
    plan: NominalPlan | None = None,
    duration: float | None = None,
    meshcat=None,
    record: bool = False,
    simulator_config=FLIGHT_SIMULATOR_CONFIG,
) -> tuple[FlightResult, object]:
    """Simulate one flight. Returns ``(FlightResult, NavigationDiagram)``.

    Args:
        duration: [s]; default ``scenario.duration`` or the trajectory's end + 3 s.
        meshcat: visualize in this Meshcat; ``record`` keeps an animation recording.
        simulator_config: Drake ``SimulatorConfig`` (default: fixed-step RK3 at 2 ms,
            :data:`tcbf_drake.simconfig.FLIGHT_SIMULATOR_CONFIG`).
    """
    nav = MakeNavigationDiagram(
        scenario, controller=controller, use_filter=use_filter, meshcat=meshcat, plan=plan
    )
    if duration is None:
        duration = scenario.duration or (nav.plan.trajectory.end_time() + 3.0)
    sim = make_simulator(nav.diagram, simulator_config)
    ctx = sim.get_mutable_context()
    nav.plant.GetMyMutableContextFromRoot(ctx).SetContinuousState(nav.initial_state())
    if meshcat is not None and record:
        nav.visualizer.StartRecording(set_transforms_while_recording=False)
    t0 = time.perf_counter()
    with single_threaded_blas():  # the per-tick solves are tiny (tcbf_drake.threads)
        sim.Initialize()
        sim.AdvanceTo(float(duration))
    wall = time.perf_counter() - t0
    if meshcat is not None and record:
        nav.visualizer.StopRecording()
    logs = _log_arrays(nav, ctx)
    label = "filtered" if use_filter else "nominal"
    return FlightResult(label, compute_metrics(nav, logs, scenario, wall, use_filter), logs), nav


def fly_both(scenario: Scenario, controller="se3", duration=None, meshcat=None, progress=None):
    """Nominal-only and filtered flights on the same nominal plan."""
    progress = progress or (lambda msg: None)
    progress("planning (RRT* + minimum snap)")
    plan = plan_nominal(scenario)
    progress(f"  {len(plan.waypoints)} waypoints, trajectory {plan.trajectory.end_time():.1f} s")
    progress("flying nominal (no filter)")
    nominal, _ = fly(
        scenario, use_filter=False, controller=controller, plan=plan, duration=duration
    )
    progress("flying filtered (tCBF-QP)")
    filtered, nav = fly(
        scenario,
        use_filter=True,
        controller=controller,
        plan=plan,
        duration=duration,
        meshcat=meshcat,
        record=meshcat is not None,
    )
    return nominal, filtered, nav


def add_fly_arguments(p: argparse.ArgumentParser) -> None:
    """Add the ``tcbf-drake fly`` options to the argparse parser ``p``."""
    p.add_argument(
        "--scenario",
        default=None,
        help="scenario YAML (path or shipped name); default: forest_demo",
    )
    p.add_argument("--out", default=None, help="output folder (default ./tcbf_out/<scenario>/)")
    p.add_argument(
        "--controller",
        default="se3",
        choices=sorted(CONTROLLERS),
        help="nominal controller (default se3)",
    )
    p.add_argument("--no-filter", action="store_true", help="fly only the nominal flight")
    p.add_argument(
        "--formulation",
        default=None,
        choices=FORMULATIONS,
        help="tCBF-QP formulation (default: the scenario's filter.formulation, "
        f"else {DEFAULT_FORMULATION})",
    )
    p.add_argument("--duration", type=float, default=None, help="simulated time [s]")
    p.add_argument("--seed", type=int, default=None, help="planner seed (overrides scenario)")
    p.add_argument(
        "--serve",
        action="store_true",
        help="keep a live meshcat (localhost) open after the flight until Ctrl-C",
    )


SUMMARY_KEYS = (
    "collided",
    "below_ground",
    "max_tilt_deg",
    "min_clearance_true",
    "min_clearance_inflated",
    "min_b2",
    "reached_goal",
    "final_goal_error",
    "max_intervention",
    "intervention_fraction",
    "qp_failures",
    "slack_max",
    "rotor_saturation_fraction",
    "so3_error_max",
    "real_time_factor",
)


def summary_table(runs: dict[str, dict]) -> str:
    """A fixed-width table of :data:`SUMMARY_KEYS` for each run (column) in ``runs``."""
    names = list(runs)
    lines = [f"{'metric':28s}" + "".join(f"{n:>14s}" for n in names)]
    for k in SUMMARY_KEYS:
        row = f"{k:28s}"
        for n in names:
            v = runs[n][k]
            row += f"{str(v):>14s}" if isinstance(v, bool) else f"{v:14.4g}"
        lines.append(row)
    return "\n".join(lines)


def _prepare_out(out: Path) -> None:
    """Create ``out`` and check that it can be written; raise :class:`ScenarioError` if not."""
    if out.exists() and not out.is_dir():
        raise ScenarioError(f"--out: {cut(str(out))} exists and is not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".tcbf_write_test"
        probe.write_text("")
        probe.unlink()
    except OSError as e:
        raise ScenarioError(f"--out: cannot write to {cut(str(out))}: {e.strerror or e}") from None


def run_fly_command(args) -> int:
    """Entry point of ``tcbf-drake fly``; exit code 2 on bad input."""
    from tcbf_drake import viz

    def progress(msg):
        print(f"[tcbf-drake] {msg}", flush=True)

    try:
        scenario = load_scenario(args.scenario or default_scenario_path())
        if args.seed is not None:
            scenario.seed = int(args.seed)
        if args.formulation is not None:
            scenario.filter.formulation = args.formulation
        if args.duration is not None and not (0 < args.duration <= MAX_DURATION_S):
            raise ScenarioError(
                f"--duration: must be a finite number in (0, {MAX_DURATION_S:g}] seconds, "
                f"got {args.duration}"
            )
        out = Path(args.out) if args.out else Path("tcbf_out") / scenario.name
        _prepare_out(out)  # before flying: a folder that cannot be written is bad input
        meshcat = viz.start_meshcat()
        if args.no_filter:
            progress("planning (RRT* + minimum snap)")
            plan = plan_nominal(scenario)
            progress("flying nominal (no filter)")
            nominal, nav = fly(
                scenario,
                use_filter=False,
                controller=args.controller,
                plan=plan,
                duration=args.duration,
                meshcat=meshcat,
                record=True,
            )
            runs = {"nominal": nominal}
        else:
            nominal, filtered, nav = fly_both(
                scenario, args.controller, args.duration, meshcat, progress
            )
            runs = {"nominal": nominal, "filtered": filtered}
    except (ScenarioError, PlanningError) as e:
        print(f"tcbf-drake fly: error: {e}", file=sys.stderr)
        return 2
    progress("writing outputs")
    metrics = {
        "scenario": scenario.name,
        "controller": args.controller,
        "formulation": scenario.filter.formulation,
        **{k: r.metrics for k, r in runs.items()},
    }
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    np.savez_compressed(
        out / "signals.npz", **{f"{k}/{n}": v for k, r in runs.items() for n, v in r.logs.items()}
    )
    title = f"tcbf-drake: {scenario.name} ({scenario.filter.formulation} formulation)"
    (out / "replay.html").write_text(viz.publish_replay(meshcat, scenario, nav, runs, title))
    viz.save_plots(out, scenario, nav, runs)
    print(f"scenario {scenario.name}, formulation {scenario.filter.formulation}")
    print(summary_table({k: r.metrics for k, r in runs.items()}))
    print(f"[tcbf-drake] wrote {out}/ (metrics.json, replay.html, signals.npz, *.png)")
    if args.serve:
        from tcbf_drake.live import LiveSession

        session = LiveSession(meshcat, scenario, controller=args.controller, duration=args.duration)
        print(
            f"[tcbf-drake] meshcat at {meshcat.web_url()} (localhost): move a slider to re-fly; "
            "Ctrl-C to stop",
            file=sys.stderr,
            flush=True,
        )
        if "filtered" in runs:
            session.adopt(nav.plan, runs, nav)
            session.serve()
        else:
            try:
                while True:
                    time.sleep(1.0)
            except KeyboardInterrupt:
                pass
        print("[tcbf-drake] meshcat stopped", file=sys.stderr, flush=True)
    return 0
