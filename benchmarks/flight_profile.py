"""Where the default flight's CPU time goes: each Python callback's own time, and the rest.

    python -m benchmarks.flight_profile [--repeats 3] [--out benchmarks/results]

The Python callbacks of the navigation diagram are wrapped (at class level, before the diagram
is built) by a timer that charges each callback its *own* CPU time (``time.thread_time``,
nested callbacks subtracted: the filter's update evaluates the controller through its input
port, and the controller's time is the controller's). What the callbacks do not account for is
Drake's own work (the simulator loop, events, the integrator, the cache, the C++ reference
source, multiplexer and logger) plus the crossings between C++ and Python. Also measured: the
same flight with every callback made trivial would still cost the *floor*
(:func:`callback_floor`): a diagram of the same shape whose Python systems return constants.
Writes ``flight_profile.{json,md}``.
"""

from __future__ import annotations

import argparse
import json
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

#: (label, module, class name, method) of the timed callbacks.
CALLBACKS = (
    (
        "plant derivative (3 per tick)",
        "tcbf_drake.quadrotor.plant",
        "QuadrotorPlant",
        "DoCalcTimeDerivatives",
    ),
    ("SO(3) projection (100 Hz)", "tcbf_drake.quadrotor.plant", "QuadrotorPlant", "_project"),
    ("SE(3) controller", "tcbf_drake.nominal.reference", "NominalController", "_calc_both"),
    ("tCBF filter update", "tcbf_drake.safety.filter", "TcbfFilter", "_update"),
    (
        "rotor mixer: saturation flags (only when read)",
        "tcbf_drake.quadrotor.plant",
        "_SaturationFlags",
        "_calc",
    ),
    ("witness block (V, b2)", "tcbf_drake.safety.witness_block", "WitnessMapBlock", "_calc_V_b2"),
)


@contextmanager
def timed_callbacks():
    """Wrap the :data:`CALLBACKS`; yields ``{label: [own CPU seconds, calls]}``."""
    import importlib

    totals = {label: [0.0, 0] for label, *_ in CALLBACKS}
    stack = []  # [children's inclusive time] per active callback
    saved = []
    for label, module, cls_name, meth in CALLBACKS:
        cls = getattr(importlib.import_module(module), cls_name)
        original = cls.__dict__.get(meth) or getattr(cls, meth)
        saved.append((cls, meth, cls.__dict__.get(meth)))

        def wrapper(self, *args, _f=original, _label=label):
            stack.append(0.0)
            t0 = time.thread_time()
            try:
                return _f(self, *args)
            finally:
                inclusive = time.thread_time() - t0
                children = stack.pop()
                totals[_label][0] += inclusive - children
                totals[_label][1] += 1
                if stack:
                    stack[-1] += inclusive

        setattr(cls, meth, wrapper)
    try:
        yield totals
    finally:
        for cls, meth, original in saved:
            if original is None:
                delattr(cls, meth)
            else:
                setattr(cls, meth, original)


def profile_flight(use_filter: bool) -> dict:
    from tcbf_drake.builder import plan_nominal
    from tcbf_drake.scenario import load_scenario
    from tcbf_drake.simulate import fly

    s = load_scenario("forest_demo")
    plan = plan_nominal(s)
    fly(s, plan=plan, use_filter=use_filter, duration=0.5)  # warm-up
    t0 = time.process_time()
    r, _ = fly(s, plan=plan, use_filter=use_filter)
    plain = time.process_time() - t0
    with timed_callbacks() as totals:
        t0 = time.thread_time()
        r, _ = fly(s, plan=plan, use_filter=use_filter)
        total = time.thread_time() - t0
    ticks = round(r.metrics.sim_time * s.filter.rate)
    rows = {
        label: {"cpu_s": cpu, "calls": n, "us_per_tick": cpu / ticks * 1e6}
        for label, (cpu, n) in totals.items()
        if n
    }
    own = sum(v["cpu_s"] for v in rows.values())
    rows["Drake (simulator, C++ systems, crossings)"] = {
        "cpu_s": total - own,
        "calls": 0,
        "us_per_tick": (total - own) / ticks * 1e6,
    }
    return {
        "sim_time": r.metrics.sim_time,
        "ticks": ticks,
        "cpu_s_uninstrumented": plain,
        "cpu_s_instrumented": total,
        "rows": rows,
    }


def callback_floor(T: float = 14.0) -> dict:
    """CPU time of the flight's *shape* with trivial Python systems: a continuous 18-state
    plant whose derivative is a constant, a 500 Hz discrete filter and a controller that copy
    a slice, a witness block, Drake's C++ mixer gain and the one multiplexed logger,
    fixed-step RK3 at 2 ms. What no Python implementation of these systems can go below on
    this machine."""
    from pydrake.systems.framework import DiagramBuilder, LeafSystem
    from pydrake.systems.primitives import LogVectorOutput, MatrixGain, Multiplexer

    from tcbf_drake.simconfig import FLIGHT_SIMULATOR_CONFIG, make_simulator

    zeros = np.zeros(18)

    class Plant(LeafSystem):
        def __init__(self):
            super().__init__()
            self.DeclareContinuousState(18)
            self.u = self.DeclareVectorInputPort("u", 4)
            self.DeclareVectorOutputPort(
                "x", 18, self.out, prerequisites_of_calc={self.all_state_ticket()}
            )

        def out(self, c, o):
            o.SetFromVector(c.get_continuous_state_vector().CopyToVector())

        def DoCalcTimeDerivatives(self, c, d):
            self.u.Eval(c)
            d.get_mutable_vector().SetFromVector(zeros)

    class Through(LeafSystem):  # controller, witness: an output computed from an input
        def __init__(self, n_in, n_out):
            super().__init__()
            self.i = self.DeclareVectorInputPort("i", n_in)
            self.n = n_out
            self.DeclareVectorOutputPort(
                "o", n_out, self.calc, prerequisites_of_calc={self.i.ticket()}
            )

        def calc(self, c, o):
            o.SetFromVector(self.i.Eval(c)[: self.n])

    class Filter(LeafSystem):
        def __init__(self):
            super().__init__()
            self.x = self.DeclareVectorInputPort("x", 18)
            self.u = self.DeclareVectorInputPort("u", 4)
            g0, g1 = self.DeclareDiscreteState(4), self.DeclareDiscreteState(26)
            self.DeclarePeriodicDiscreteUpdateEvent(0.002, 0.0, self.update)
            self.DeclareStateOutputPort("u_safe", g0)
            self.DeclareStateOutputPort("telemetry", g1)

        def update(self, c, ds):
            self.x.Eval(c)
            ds.get_mutable_vector(0).SetFromVector(self.u.Eval(c))
            ds.get_mutable_vector(1).SetFromVector(np.zeros(26))

    b = DiagramBuilder()
    plant, ctrl = b.AddSystem(Plant()), b.AddSystem(Through(18, 4))
    filt, mixer, witness = (
        b.AddSystem(Filter()),
        b.AddSystem(MatrixGain(np.eye(4))),
        b.AddSystem(Through(18, 13)),
    )
    b.Connect(plant.get_output_port(), ctrl.get_input_port())
    b.Connect(plant.get_output_port(), filt.get_input_port(0))
    b.Connect(ctrl.get_output_port(), filt.get_input_port(1))
    b.Connect(filt.get_output_port(0), mixer.get_input_port())
    b.Connect(mixer.get_output_port(), plant.get_input_port())
    b.Connect(plant.get_output_port(), witness.get_input_port())
    ports = [
        plant.get_output_port(),
        filt.get_output_port(1),
        filt.get_output_port(0),
        witness.get_output_port(),
    ]
    mux = b.AddSystem(Multiplexer([p.size() for p in ports]))
    for i, p in enumerate(ports):
        b.Connect(p, mux.get_input_port(i))
    LogVectorOutput(mux.get_output_port(), b, 0.002)
    sim = make_simulator(b.Build(), FLIGHT_SIMULATOR_CONFIG)
    sim.Initialize()
    t0 = time.process_time()
    sim.AdvanceTo(T)
    cpu = time.process_time() - t0
    return {"cpu_s": cpu, "sim_time": T, "us_per_tick": cpu / (T * 500) * 1e6, "rtf": T / cpu}


def markdown(res) -> str:
    lines = []
    for label in ("filtered", "nominal"):
        r = res[label]
        lines += [
            f"**{label}** flight, {r['sim_time']:.0f} s, {r['ticks']} ticks: "
            f"{r['cpu_s_uninstrumented']:.2f} s CPU uninstrumented "
            f"({r['sim_time'] / r['cpu_s_uninstrumented']:.1f}× real time), "
            f"{r['cpu_s_instrumented']:.2f} s instrumented.",
            "",
            "| where | µs per tick | share |",
            "|---|---|---|",
        ]
        total = sum(v["us_per_tick"] for v in r["rows"].values())
        for name, v in sorted(r["rows"].items(), key=lambda kv: -kv[1]["us_per_tick"]):
            lines.append(f"| {name} | {v['us_per_tick']:.0f} | {v['us_per_tick'] / total:.0%} |")
        lines.append("")
    f = res["floor"]
    lines.append(
        f"Floor (the same diagram shape, trivial Python systems): {f['us_per_tick']:.0f} µs per "
        f"tick, {f['rtf']:.0f}× real time at best."
    )
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="benchmarks/results")
    args = ap.parse_args(argv)
    from tcbf_drake.threads import single_threaded_blas

    with single_threaded_blas():
        res = {
            "filtered": profile_flight(True),
            "nominal": profile_flight(False),
            "floor": callback_floor(),
        }
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "flight_profile.json").write_text(json.dumps(res, indent=2))
    (out / "flight_profile.md").write_text(markdown(res))
    print(markdown(res))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
