"""Meshcat scenes (the paper's Figure 1) and matplotlib plots (Figure 2 and more)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from pydrake.geometry import Meshcat, MeshcatParams, Rgba, Sphere
from pydrake.math import RigidTransform

from tcbf_drake.quadrotor import state as qs

RED = Rgba(0.85, 0.1, 0.1, 1.0)
GREEN = Rgba(0.0, 0.75, 0.0, 1.0)
BLACK = Rgba(0.0, 0.0, 0.0, 1.0)
PURPLE = Rgba(0.55, 0.0, 0.85, 0.35)
ORANGE = Rgba(1.0, 0.55, 0.0, 1.0)


def start_meshcat(port: int | None = None) -> Meshcat:
    """A Meshcat server bound to localhost only."""
    params = MeshcatParams()
    params.host = "localhost"
    if port is not None:
        params.port = port
    return Meshcat(params)


def _line(meshcat, path, points, rgba, width=3.0):
    pts = np.asarray(points, dtype=float).T
    meshcat.SetLine(path, pts, line_width=width, rgba=rgba)


def titled_html(html: str, title: str) -> str:
    """``html`` (meshcat's ``StaticHtml()``) with its ``<title>`` set to ``title``."""
    import html as html_lib
    import re

    tag = f"<title>{html_lib.escape(title)}</title>"
    if re.search(r"<title>.*?</title>", html, flags=re.S):
        return re.sub(r"<title>.*?</title>", tag, html, count=1, flags=re.S)
    return html.replace("<head>", f"<head>{tag}", 1)


def draw_scene(meshcat: Meshcat, scenario, nav, runs: dict, sphere_spacing: float = 0.25):
    """Obstacles (red), RRT* path (green line, waypoints as green dots), nominal minimum-snap
    trajectory (black), the
    filtered flight as semi-transparent purple spheres of body radius (every
    ``sphere_spacing`` s), and the nominal flight actually flown (orange)."""
    meshcat.Delete("/tcbf")
    lo, hi = np.asarray(scenario.bounds.lower, float), np.asarray(scenario.bounds.upper, float)
    center = 0.5 * (lo + hi)
    span = float(np.max(hi - lo))
    meshcat.SetCameraPose(center + np.array([-0.2, -0.55, 0.4]) * span, center)
    for i, (c, r) in enumerate(zip(scenario.centers, scenario.radii, strict=True)):
        meshcat.SetObject(f"/tcbf/obstacles/{i}", Sphere(float(r)), RED)
        meshcat.SetTransform(f"/tcbf/obstacles/{i}", RigidTransform(c))
    _line(meshcat, "/tcbf/rrt_path", nav.plan.waypoints, GREEN, 4.0)
    for k, w in enumerate(nav.plan.waypoints):  # WebGL draws lines 1 px wide: mark waypoints
        meshcat.SetObject(f"/tcbf/rrt_waypoints/{k}", Sphere(0.08), GREEN)
        meshcat.SetTransform(f"/tcbf/rrt_waypoints/{k}", RigidTransform(w))
    traj = nav.plan.trajectory
    ts = np.linspace(traj.start_time(), traj.end_time(), 400)
    _line(meshcat, "/tcbf/minimum_snap", traj.vector_values(ts).T, BLACK, 3.0)
    if "nominal" in runs:
        _line(meshcat, "/tcbf/nominal_flight", runs["nominal"].logs["state"][qs.P].T, ORANGE)
    if "filtered" in runs:
        logs = runs["filtered"].logs
        t, X = logs["state_t"], logs["state"]
        step = max(int(round(sphere_spacing / max(t[1] - t[0], 1e-9))), 1)
        for k, idx in enumerate(range(0, len(t), step)):
            meshcat.SetObject(f"/tcbf/filtered_flight/{k}", Sphere(nav.params.body_radius), PURPLE)
            meshcat.SetTransform(f"/tcbf/filtered_flight/{k}", RigidTransform(X[qs.P, idx]))


def save_plots(out: Path, scenario, nav, runs: dict) -> list[Path]:
    """Write figure2_barriers_clearance.png, paths_3d.png, inputs.png into ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    files = []
    run = runs.get("filtered", runs["nominal"])
    t, X = run.logs["state_t"], run.logs["state"]
    params = nav.params
    if len(scenario.obstacles):
        b2 = np.array([nav.transfer.value(x) for x in X.T])
        dist = np.linalg.norm(X[qs.P].T[:, None, :] - scenario.centers[None], axis=2)
        true_c = (dist - scenario.radii - params.body_radius).min(axis=1)
        infl_c = (dist - scenario.inflated_radii(params)).min(axis=1)
        fig, ax = plt.subplots(1, 2, figsize=(12, 4.2))
        for i in range(b2.shape[1]):
            ax[0].plot(t, b2[:, i], lw=1.0, alpha=0.8)
        ax[0].plot(t, b2.min(axis=1), "k--", lw=2.0, label="min_i b2,i")
        ax[0].axhline(0.0, color="grey", lw=0.8)
        ax[0].set(
            xlabel="t [s]",
            ylabel="b2 [m²/s]",
            title=f"transferred barriers ({run.label}, {scenario.filter.formulation})",
        )
        ax[0].set_ylim(min(-1.0, b2.min() * 1.1), np.percentile(b2, 60) * 1.2 + 1)
        ax[0].legend()
        ax[1].plot(t, true_c, label="true clearance")
        ax[1].plot(t, infl_c, label="inflated clearance")
        if "nominal" in runs and run.label != "nominal":
            Xn, tn = runs["nominal"].logs["state"], runs["nominal"].logs["state_t"]
            dn = np.linalg.norm(Xn[qs.P].T[:, None, :] - scenario.centers[None], axis=2)
            ax[1].plot(
                tn,
                (dn - scenario.radii - params.body_radius).min(axis=1),
                ":",
                label="true clearance, nominal flight",
            )
        ax[1].axhline(0.0, color="k", lw=0.8)
        ax[1].set(xlabel="t [s]", ylabel="clearance [m]", title="minimum obstacle clearance")
        ax[1].legend()
        fig.tight_layout()
        files.append(out / "figure2_barriers_clearance.png")
        fig.savefig(files[-1], dpi=110)
        plt.close(fig)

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
    traj = nav.plan.trajectory
    P = traj.vector_values(np.linspace(traj.start_time(), traj.end_time(), 400))
    ax.plot(P[0], P[1], P[2], "k-", lw=1.5, label="minimum snap (nominal)")
    for name, style in (
        ("nominal", ("orange", "nominal flight")),
        ("filtered", ("purple", "filtered flight")),
    ):
        if name in runs:
            Xr = runs[name].logs["state"]
            ax.plot(Xr[0], Xr[1], Xr[2], color=style[0], lw=2, label=style[1])
    ax.set(
        xlabel="x [m]",
        ylabel="y [m]",
        zlabel="z [m]",
        title=f"{scenario.name} ({scenario.filter.formulation} formulation)",
    )
    lo, hi = np.asarray(scenario.bounds.lower), np.asarray(scenario.bounds.upper)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(hi - lo)
    ax.legend(loc="upper left")
    files.append(out / "paths_3d.png")
    fig.savefig(files[-1], dpi=110)
    plt.close(fig)

    fig, axs = plt.subplots(4, 1, figsize=(10, 8), sharex=True)
    labels = ["f [N]", "M_x [N m]", "M_y [N m]", "M_z [N m]"]
    for i in range(4):
        axs[i].plot(run.logs["u_nom_t"], run.logs["u_nom"][i], label="u_nom", lw=1)
        axs[i].plot(run.logs["u_applied_t"], run.logs["u_applied"][i], "--", label="u_safe", lw=1)
        axs[i].set_ylabel(labels[i])
    axs[0].legend()
    axs[-1].set_xlabel("t [s]")
    fig.suptitle(f"nominal and filtered inputs ({run.label} flight, {scenario.filter.formulation})")
    fig.tight_layout()
    files.append(out / "inputs.png")
    fig.savefig(files[-1], dpi=110)
    plt.close(fig)
    return files


#: Flags for a headless Chromium screenshot of a replay (software WebGL, no network, no sync).
CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-quic",
)


def find_chromium():
    """The path of a Chromium executable, or ``None`` (``apt-get install chromium``)."""
    import shutil

    return shutil.which("chromium") or shutil.which("chromium-browser")


def headless_screenshot(html, png, user_data_dir, *, size=(1024, 700), budget_ms=2500):
    """Screenshot ``html`` (a replay) into ``png`` with headless Chromium.

    The replay animates with software WebGL (SwiftShader), so every virtual-time frame costs
    real CPU: the virtual-time budget is short (2.5 s ≈ 150 frames), with one retry from a
    fresh profile if Chromium does not finish within 180 s.

    Raises:
        FileNotFoundError: no Chromium.  subprocess errors: Chromium failed twice.
    """
    import subprocess
    from pathlib import Path

    chromium = find_chromium()
    if chromium is None:
        raise FileNotFoundError("headless Chromium not found: apt-get install chromium")
    html = Path(html).resolve()
    for attempt in range(2):
        cmd = [
            chromium,
            *CHROMIUM_FLAGS,
            f"--user-data-dir={user_data_dir}-{attempt}",
            f"--window-size={size[0]},{size[1]}",
            f"--virtual-time-budget={budget_ms}",
            f"--screenshot={png}",
            html.as_uri(),
        ]
        try:
            subprocess.run(cmd, check=True, capture_output=True, timeout=180)
            return
        except subprocess.TimeoutExpired:
            if attempt == 1:
                raise
