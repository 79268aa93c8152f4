"""Figures of a flight pair, as ``tcbf-drake fly`` writes them (matplotlib, Agg).

* ``figure2_barriers_clearance.png`` — the paper's Figure 2, extended: ``min_i b2,i`` (eq. (8))
  of the nominal and the filtered flight on a symmetric-log axis (linear within
  ``±linthresh`` of 0, so the band around 0 where the filter works is readable), the barrier
  the formulation keeps when it differs from ``b2``, and the true and inflated clearance;
  the ticks where the filter was active, needed slack or fell back are shaded.
* ``views_top_side.png`` — top (x–y) and side (x–z) views: obstacles (filled) and their
  inflated shells ρ_i (dashed circles; a sphere projects to a disc in any view), the bounds,
  start and goal, the RRT* path, the minimum-snap curve, and both flights.
* ``paths_3d.png`` — the same in 3D, the minimum-snap curve drawn on top.
* ``inputs.png`` — thrust and moments, nominal and applied, with the status shaded.

Every function returns the ``Figure`` (tests read its artists); :func:`save_figures` writes
them all.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tcbf_drake.metrics import STATUS_NAMES, min_clearances, tick_status
from tcbf_drake.quadrotor import state as qs

#: Shading of the status spans: status name -> (colour, alpha). "nominal" is not shaded.
SHADES = {"active": ("tab:blue", 0.12), "slack": ("gold", 0.45), "fallback": ("black", 0.35)}
FLIGHT_COLOURS = {"nominal": "tab:orange", "filtered": "purple"}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def status_spans(t, s, which: int) -> list[tuple[float, float]]:
    """Maximal time intervals ``[t_a, t_b)`` over which ``s == which`` (``t`` the tick times,
    each tick lasting until the next; the last one as long as the one before)."""
    t = np.asarray(t, dtype=float)
    s = np.asarray(s)
    if not len(t):
        return []
    dt = float(t[-1] - t[-2]) if len(t) > 1 else 0.0
    ends = np.append(t[1:], t[-1] + dt)
    on = np.concatenate([[False], s == which, [False]])
    starts = np.flatnonzero(on[1:] & ~on[:-1])
    stops = np.flatnonzero(~on[1:] & on[:-1]) - 1
    return [(float(t[a]), float(ends[b])) for a, b in zip(starts, stops, strict=True)]


def shade_status(ax, logs: dict) -> dict[str, int]:
    """Shade ``ax`` where the filtered flight in ``logs`` was active, used slack or fell
    back (:data:`SHADES`); returns the number of spans per status."""
    if "status" not in logs:
        return {}
    t, s = tick_status(logs)
    counts = {}
    for name, (colour, alpha) in SHADES.items():
        spans = status_spans(t, s, STATUS_NAMES.index(name))
        for k, (a, b) in enumerate(spans):
            ax.axvspan(
                a, b, color=colour, alpha=alpha, lw=0, label=f"filter {name}" if k == 0 else None
            )
        counts[name] = len(spans)
    return counts


def figure_barriers(scenario, nav, runs: dict, *, linthresh: float = 0.1):
    """Figure 2: ``min_i b2,i`` [m²/s] (symlog axis, linear within ``±linthresh``) and the
    minimum clearance [m] of each flight, with the filter's status shaded."""
    plt = _plt()
    fig, ax = plt.subplots(2, 1, figsize=(11, 7.5), sharex=True)
    params = nav.params
    form = scenario.filter.formulation
    for name in ("nominal", "filtered"):
        if name not in runs:
            continue
        logs = runs[name].logs
        b2 = nav.transfer.values(logs["state"].T).min(axis=1)
        ax[0].plot(
            logs["state_t"],
            b2,
            color=FLIGHT_COLOURS[name],
            lw=1.6,
            label=f"{name} flight: min_i b2,i",
        )
        true_c, infl_c = min_clearances(scenario, params, logs["state"][qs.P].T, logs["state_t"])
        ax[1].plot(
            logs["state_t"],
            true_c,
            color=FLIGHT_COLOURS[name],
            lw=1.6,
            label=f"{name}: true clearance",
        )
        if name == "filtered":
            ax[1].plot(
                logs["state_t"],
                infl_c,
                "--",
                color="purple",
                lw=1.0,
                label="filtered: inflated clearance (to ρ_i)",
            )
    filtered = runs.get("filtered")
    if filtered is not None and form != "paper" and "min_b2" in filtered.logs:
        kept = "b3" if form == "backstep" else "b1(Π(x2))"
        ax[0].plot(
            filtered.logs["min_b2_t"],
            filtered.logs["min_b2"][0],
            ":",
            color="black",
            lw=1.2,
            label=f"filtered: barrier the {form} formulation keeps ({kept})",
        )
    for a in ax:
        a.axhline(0.0, color="grey", lw=0.9)
        if filtered is not None:
            shade_status(a, filtered.logs)
    ax[0].set_yscale("symlog", linthresh=linthresh)
    ax[0].set(
        ylabel="b2 [m²/s] (symlog)",
        title=f"{scenario.name}: transferred barrier and clearance ({form} formulation)",
    )
    ax[1].set(xlabel="t [s]", ylabel="min clearance [m]")
    for a in ax:
        a.legend(loc="best", fontsize=8)
        a.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def _draw_shapes(ax, scenario, inflation, dims, plt, first=True):
    """The shapes other than static spheres, projected on the axes ``dims``: filled outlines
    (the convex hull of :meth:`~tcbf_drake.core.shapes.ShapeSet.outline_points`) and the
    inflated shells dashed, at t = 0 (moving ones lighter); half-spaces are not drawn."""
    from scipy.spatial import ConvexHull

    shapes = scenario.shape_set()
    moving = shapes.moving_mask()
    span = float(np.max(np.subtract(scenario.bounds.upper, scenario.bounds.lower)))
    big = shapes.bound_radii() > DASHED_SPAN_MAX * span  # drawn solid (see DASHED_SPAN_MAX)
    for j in range(len(shapes)):
        body = dict(color="tab:red", alpha=0.3 if moving[j] else 0.55, lw=0)
        shell = dict(fill=False, ls="-" if big[j] else "--", color="darkcyan", lw=0.9)
        for grow, kw in ((0.0, body), (inflation, shell)):
            pts = shapes.outline_points(j, 0.0, grow)[:, list(dims)]
            if len(pts) < 3:
                continue
            try:
                hull = pts[ConvexHull(pts).vertices]
            except Exception:  # a degenerate projection (a flat shape seen edge-on)
                continue
            label = None
            if first and j == 0:
                label = "obstacle" if grow == 0.0 else "inflated shell ρ_i"
            ax.add_patch(plt.Polygon(hull, closed=True, label=label, **kw))


#: A dashed circle larger than this many view spans is drawn solid: Agg renders every dash
#: of its circumference (a 1e6 m sphere took 14 s per figure), not only those in view.
DASHED_SPAN_MAX = 100.0


def _draw_view(ax, scenario, nav, runs, dims, plt):
    i, j = dims
    params = nav.params
    rho = scenario.inflated_radii(params)
    span = float(np.max(np.subtract(scenario.bounds.upper, scenario.bounds.lower)))
    for k, (c, r) in enumerate(zip(scenario.centers, scenario.radii, strict=True)):
        ax.add_patch(
            plt.Circle(
                (c[i], c[j]),
                r,
                color="tab:red",
                alpha=0.55,
                lw=0,
                label="obstacle" if k == 0 else None,
            )
        )
        ax.add_patch(
            plt.Circle(
                (c[i], c[j]),
                rho[k],
                fill=False,
                ls="--" if rho[k] <= DASHED_SPAN_MAX * span else "-",
                color="darkcyan",
                lw=0.9,
                label="inflated shell ρ_i" if k == 0 else None,
            )
        )
    _draw_shapes(ax, scenario, params.body_radius + scenario.filter.margin, dims, plt,
                 first=not len(scenario.centers))  # fmt: skip
    lo, hi = np.asarray(scenario.bounds.lower, float), np.asarray(scenario.bounds.upper, float)
    ax.add_patch(
        plt.Rectangle(
            (lo[i], lo[j]),
            hi[i] - lo[i],
            hi[j] - lo[j],
            fill=False,
            color="grey",
            lw=1.0,
            label="bounds",
        )
    )
    wp = nav.plan.waypoints
    ax.plot(wp[:, i], wp[:, j], "-o", color="green", ms=3, lw=1.0, label="RRT* path")
    for name in ("nominal", "filtered"):
        if name in runs:
            P = runs[name].logs["state"][qs.P]
            ax.plot(P[i], P[j], color=FLIGHT_COLOURS[name], lw=1.8, label=f"{name} flight")
    traj = nav.plan.trajectory
    P = traj.vector_values(np.linspace(traj.start_time(), traj.end_time(), 400))
    ax.plot(P[i], P[j], "--", color="black", lw=1.1, zorder=5, label="minimum snap")
    s, g = np.asarray(scenario.start, float), np.asarray(scenario.goal, float)
    ax.plot(s[i], s[j], "s", color="tab:blue", ms=8, zorder=6, label="start")
    ax.plot(g[i], g[j], "*", color="darkgreen", ms=13, zorder=6, label="goal")
    names = "xyz"
    ax.set(xlabel=f"{names[i]} [m]", ylabel=f"{names[j]} [m]", aspect="equal")
    ax.set_xlim(lo[i] - 0.2, hi[i] + 0.2)
    ax.set_ylim(lo[j] - 0.2, hi[j] + 0.2)
    ax.grid(alpha=0.3)


def figure_views(scenario, nav, runs: dict):
    """Top (x–y) and side (x–z) views of both flights, obstacles and ρ_i as circles."""
    plt = _plt()
    fig, ax = plt.subplots(2, 1, figsize=(10, 9))
    _draw_view(ax[0], scenario, nav, runs, (0, 1), plt)
    ax[0].set_title(f"{scenario.name}: top view")
    _draw_view(ax[1], scenario, nav, runs, (0, 2), plt)
    ax[1].set_title("side view")
    ax[0].legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    fig.tight_layout()
    return fig


def figure_paths_3d(scenario, nav, runs: dict):
    """Obstacles, the RRT* path, both flights and the minimum-snap curve (on top) in 3D."""
    plt = _plt()
    fig = plt.figure(figsize=(8, 6.5))
    ax = fig.add_subplot(projection="3d")
    u, v = np.mgrid[0 : 2 * np.pi : 24j, 0 : np.pi : 12j]
    for c, r in zip(scenario.centers, scenario.radii, strict=True):
        ax.plot_surface(
            c[0] + r * np.cos(u) * np.sin(v),
            c[1] + r * np.sin(u) * np.sin(v),
            c[2] + r * np.cos(v),
            color="red",
            alpha=0.25,
            linewidth=0,
        )
    wp = nav.plan.waypoints
    ax.plot(wp[:, 0], wp[:, 1], wp[:, 2], "g-o", ms=3, label="RRT* path")
    for name in ("nominal", "filtered"):
        if name in runs:
            X = runs[name].logs["state"]
            ax.plot(X[0], X[1], X[2], color=FLIGHT_COLOURS[name], lw=2, label=f"{name} flight")
    traj = nav.plan.trajectory
    P = traj.vector_values(np.linspace(traj.start_time(), traj.end_time(), 400))
    ax.plot(P[0], P[1], P[2], "--", color="black", lw=1.3, zorder=10, label="minimum snap")
    lo, hi = np.asarray(scenario.bounds.lower), np.asarray(scenario.bounds.upper)
    ax.set(
        xlabel="x [m]",
        ylabel="y [m]",
        zlabel="z [m]",
        title=f"{scenario.name} ({scenario.filter.formulation} formulation)",
    )
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(hi - lo)
    ax.legend(loc="upper left")
    return fig


INPUT_LABELS = ("thrust f [N]", "moment M_x [N m]", "moment M_y [N m]", "moment M_z [N m]")


def figure_inputs(scenario, nav, runs: dict):
    """Nominal and applied ``(f, M)`` of the filtered flight (else the nominal one), units on
    every axis, the filter's status shaded."""
    plt = _plt()
    run = runs.get("filtered", runs.get("nominal"))
    logs = run.logs
    fig, axs = plt.subplots(4, 1, figsize=(10, 8.5), sharex=True)
    for i in range(4):
        axs[i].plot(
            logs["u_nom_t"], logs["u_nom"][i], color="tab:orange", lw=1.0, label="u_nom (nominal)"
        )
        axs[i].plot(
            logs["u_applied_t"],
            logs["u_applied"][i],
            "--",
            color="purple",
            lw=1.0,
            label="u_safe (applied)",
        )
        shade_status(axs[i], logs)
        axs[i].set_ylabel(INPUT_LABELS[i])
        axs[i].grid(alpha=0.3)
    axs[0].legend(loc="upper right", fontsize=8, ncol=3)
    axs[-1].set_xlabel("t [s]")
    fig.suptitle(
        f"{scenario.name}: nominal and applied inputs "
        f"({run.label} flight, {scenario.filter.formulation} formulation)"
    )
    fig.tight_layout()
    return fig


#: File name -> figure function, in the order ``save_figures`` writes them.
FIGURES = {
    "figure2_barriers_clearance.png": figure_barriers,
    "views_top_side.png": figure_views,
    "paths_3d.png": figure_paths_3d,
    "inputs.png": figure_inputs,
}


def figure_files(scenario) -> list[str]:
    """The names :func:`save_figures` writes for ``scenario``, in order (Figure 2 only when
    there are obstacles)."""
    return [
        name
        for name, make in FIGURES.items()
        if not (make is figure_barriers and not len(scenario.centers))
    ]


def save_figures(out: Path, scenario, nav, runs: dict, dpi: int = 110) -> list[Path]:
    """Write :func:`figure_files` into the folder ``out``, each file atomically
    (:func:`tcbf_drake.outputs.write_atomic`). Returns the paths written."""
    import io

    from tcbf_drake.outputs import write_atomic

    plt = _plt()
    out = Path(out)
    files = []
    for name in figure_files(scenario):
        fig = FIGURES[name](scenario, nav, runs)
        buf = io.BytesIO()
        try:
            fig.savefig(buf, dpi=dpi, format="png")
        finally:
            plt.close(fig)
        write_atomic(out / name, buf.getvalue())
        files.append(out / name)
    return files
