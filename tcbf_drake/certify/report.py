"""The human-readable report of a :func:`~tcbf_drake.certify.run.certify` document."""

from __future__ import annotations

import numpy as np

from tcbf_drake.core.validity import JSON_INF


def _fmt_margin(value):
    """A margin for the human report: ``±JSON_INF`` (the JSON stand-in for ±∞) as ``±inf``."""
    if value >= JSON_INF:
        return "+inf"
    if value <= -JSON_INF:
        return "-inf"
    return f"{value:.6g}"


def _fmt_vec(v):
    return "[" + ", ".join(f"{float(x):+.3f}" for x in np.asarray(v).reshape(-1)) + "]"


def format_report(doc: dict) -> str:
    """The human-readable report of a :func:`~tcbf_drake.certify.run.certify` document."""
    pct = 100.0
    lines = [
        f"certify {doc['scenario']}: formulation {doc['formulation']}, input set "
        f"{doc['input_set']} ({doc['input_set_kind']}, rotor floor {doc['rotor_floor']}), "
        f"{doc['samples']} samples (seed {doc['seed']}), {doc['rows']} rows, "
        f"{doc['seconds']:.2f} s",
        f"  sampled: |v| <= {doc['speed_max']} m/s, tilt <= {doc['tilt_max_deg']} deg, "
        f"|Omega_i| <= {doc['rate_max']} rad/s, b1 band ±{doc['near']}, pairs "
        f"{doc['pair_fraction']:.0%}, "
        + ("in the safe set of the other obstacles" if doc["safe_only"] else "unsafe kept"),
        f"  Definition 1 fails at {doc['fraction'] * pct:.2f}% of states "
        f"({doc['violating_states']} states, {doc['violations']} (state, row) pairs); "
        f"the drawn obstacle's row at {doc['level_set_row_fraction'] * pct:.2f}%",
        f"  rows jointly infeasible at {doc['joint_fraction'] * pct:.2f}% of states "
        f"({doc['joint_violations']})",
    ]
    if "pair" in doc:  # a fleet: one vehicle with a partner (braking_fleet_rows)
        q = doc["pair"]
        lines.insert(2, (
            f"  fleet: one vehicle with a partner, pair row {q['row']} (separation "
            f"{q['separation']:g} m, pair budget {q['a_pair']:g} m/s², speed limit "
            f"{q['speed_limit']:g} m/s); {q['share']:.0%} of the samples on the pair's b = 0"
        ))  # fmt: skip
    w = doc["worst"]
    if w is not None:
        lines += [
            f"  worst sample: margin {_fmt_margin(w['margin'])} on row {w['row']} "
            f"(sample {w['index']}), angle {w['angle_deg']:.2f} deg, tilt {w['tilt_deg']:.2f} deg, "
            f"|v| {w['speed']:.3f} m/s"
            + (f", b1 {w['b1']:.2e}" if "b1" in w else ", a half-space or shape row"),
            f"    p {_fmt_vec(w['p'])}  v {_fmt_vec(w['v'])}  Omega {_fmt_vec(w['Omega'])}",
            f"    R e3 {_fmt_vec(np.asarray(w['R'])[:, 2])}"
            + (
                f"  |p - c| {w['distance_to_center']:.4f} m (rho {w['inflated_radius']:.4f} m)"
                if "distance_to_center" in w
                else f"  signed distance {w.get('signed_distance', float('nan')):.4f} m"
            ),
        ]
    hist = doc["histogram"]
    if hist is not None:
        lines.append("  violation fraction by angle(p - c, R e3) [deg]:")
        edges = hist["edges_deg"]
        for k, (n, nv, f) in enumerate(
            zip(hist["counts"], hist["violations"], hist["fraction"], strict=True)
        ):
            if n:
                lines.append(
                    f"    [{edges[k]:5.0f}, {edges[k + 1]:5.0f})  {n:7d} samples  {nv:6d} fail"
                    f"  {f * pct:6.2f}%"
                )
    fz = doc["falsified"]
    if fz is None:
        lines.append("  falsifier: not run (turned off, or every sampled margin is +inf)")
    else:
        word = "lower than" if fz["improved"] else "not below"
        lines.append(
            f"  falsifier: {fz['starts']} descents, {fz['evaluations']} evaluations: margin "
            f"{_fmt_margin(fz['margin'])} on row {fz['row']} ({word} the sampled worst), angle "
            f"{fz['angle_deg']:.2f} deg, tilt {fz['tilt_deg']:.2f} deg"
            + (f", b1 {fz['b1']:.2e}" if "b1" in fz else ", a half-space or shape row")
        )
    lines.append("  result: " + ("VIOLATED" if doc["violated"] else "no violation found"))
    return "\n".join(lines)
