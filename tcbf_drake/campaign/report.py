"""Campaign report: Wilson intervals, the results table and the plots of ``report.md``."""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np

from tcbf_drake.campaign.execution import MODES, _valid_rows
from tcbf_drake.figures import FLIGHT_COLOURS
from tcbf_drake.outputs import write_atomic


def wilson_interval(k: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """95% Wilson score interval for a binomial proportion ``k/n``."""
    if n == 0:
        return (float("nan"), float("nan"))
    p = k / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, centre - half), min(1.0, centre + half))


def read_rows(csv_path: Path) -> list[dict]:
    """Rows of the results table; for a key flown more than once (a failure retried by a
    rerun) the last row counts."""
    last = {r["key"]: r for r in _valid_rows(Path(csv_path))}
    return list(last.values())


#: The report's columns: those of README's and docs' campaign and formulation tables (flights
#: with slack, with a QP failure, ground contacts, the lowest clearances), then distributions.
REPORT_COLUMNS = (
    "unsafe rate (95% CI)",
    "parameters",
    "mode",
    "flights",
    "failed",
    "unsafe",
    "collisions",
    "collision rate (95% CI)",
    "ground contacts",
    "slack flights",
    "QP-failure flights",
    "reached goal",
    "min true clearance [m]",
    "min inflated clearance [m]",
    "median min clearance [m]",
    "median intervention",
    "QP failures (ticks)",
    "median RTF",
)


def summarize(csv_path: Path, out: Path | None = None) -> str:
    """Markdown report (collision rates with 95% CIs, distributions) and plots."""
    rows = read_rows(csv_path)
    out = Path(out or Path(csv_path).parent)
    lines = [f"# Safety campaign: {Path(csv_path).parent.name}", ""]
    groups = sorted({r["params"] for r in rows})
    lines += ["| " + " | ".join(REPORT_COLUMNS) + " |", "|" + "---|" * len(REPORT_COLUMNS)]
    stats = {}
    for g in groups:
        for mode in MODES:
            rs = [r for r in rows if r["params"] == g and r["mode"] == mode]
            ok = [r for r in rs if r["status"] == "ok"]
            k = sum(r["collided"] == "True" for r in ok)
            lo, hi = wilson_interval(k, len(ok))
            # rows written before the `safe` column existed count as unsafe on a collision
            unsafe = sum(r.get("safe", str(r["collided"] != "True")) != "True" for r in ok)
            ulo, uhi = wilson_interval(unsafe, len(ok))
            urate = unsafe / len(ok) if ok else float("nan")
            goal = sum(r.get("reached_goal") == "True" for r in ok)
            slack = sum(float(r.get("slack_ticks") or 0) > 0 for r in ok)
            qpf_flights = sum(float(r.get("qp_failures") or 0) > 0 for r in ok)
            ground = sum("ground" in (r.get("unsafe_reason") or "") for r in ok)
            inflated = [float(r.get("min_clearance_inflated") or "nan") for r in ok]
            clear = np.array([float(r["min_clearance_true"]) for r in ok]) if ok else np.array([])
            interv = (
                np.array([float(r["intervention_fraction"]) for r in ok]) if ok else np.array([])
            )
            qpf = sum(int(float(r["qp_failures"])) for r in ok)
            rtf = np.array([float(r["real_time_factor"]) for r in ok]) if ok else np.array([])
            stats[(g, mode)] = (clear, interv, rtf)
            rate = k / len(ok) if ok else float("nan")
            med = lambda a: f"{np.median(a):.3f}" if a.size else "–"  # noqa: E731
            low = lambda a: f"{np.nanmin(a):+.3f}" if np.isfinite(a).any() else "–"  # noqa: E731
            lines.append(
                f"| {urate:.1%} [{ulo:.1%}, {uhi:.1%}] | {g} | {mode} | {len(rs)} | "
                f"{len(rs) - len(ok)} | {unsafe} | {k} | {rate:.1%} [{lo:.1%}, {hi:.1%}] | "
                f"{ground} | {slack} | {qpf_flights} | {goal}/{len(ok)} | {low(clear)} | "
                f"{low(np.array(inflated))} | {med(clear)} | {med(interv)} | {qpf} | "
                f"{med(rtf)} |"
            )
    failed = [r for r in rows if r["status"] != "ok"]
    if failed:
        lines += ["", "## Failed flights", ""]
        lines += [f"- {r['world']} {r['mode']} {r['params']}: {r['error']}" for r in failed]
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(14, 4))
    for (g, mode), (clear, interv, rtf) in stats.items():
        label = f"{mode} {g if len(groups) > 1 else ''}".strip()
        # one parameter set: the flights' colours of every other figure (nominal orange,
        # filtered purple); several: one colour per (set, mode), matplotlib's cycle
        style = {"color": FLIGHT_COLOURS[mode]} if len(groups) == 1 else {}
        if clear.size:
            ax[0].hist(clear, bins=20, alpha=0.5, label=label, **style)
            ax[1].hist(interv, bins=20, alpha=0.5, label=label, **style)
            ax[2].hist(rtf, bins=20, alpha=0.5, label=label, **style)
    ax[0].axvline(0, c="k")
    ax[0].set(xlabel="min true clearance [m]", ylabel="flights")
    ax[1].set(xlabel="intervention fraction")
    ax[2].set(xlabel="real-time factor")
    ax[0].legend()
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, dpi=100, format="png")
    plt.close(fig)
    write_atomic(out / "campaign_distributions.png", buf.getvalue())
    lines += ["", "![distributions](campaign_distributions.png)", ""]
    report = "\n".join(lines) + "\n"
    write_atomic(out / "report.md", report)
    return report
