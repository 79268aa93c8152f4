"""Integrators of the project.

``runge_kutta3`` (Drake's error-controlled RK3) with accuracy 1e-6 and a 2 ms step cap.
Why: the closed loop is a continuous plant under a 500 Hz zero-order-hold controller, so the
integrator must stop at every 2 ms control tick anyway; between ticks the input is constant and
the dynamics smooth, where an error-controlled 3rd-order method takes one or two steps per tick
at 1e-6 accuracy. Drift off SO(3) is removed by the plant's projection event (10 ms), which
keeps ``‖RᵀR − I‖`` at about 1e-7 over 60 s of tumbling at up to 25 rad/s (1e-4 without the
projection; test ``test_quadrotor_simulation.py``), well inside the 1e-6 requirement.
"""

from pydrake.systems.analysis import ApplySimulatorConfig, Simulator, SimulatorConfig

DEFAULT_SIMULATOR_CONFIG = SimulatorConfig(
    integration_scheme="runge_kutta3",
    accuracy=1e-6,
    max_step_size=2e-3,
    use_error_control=True,
)


#: The integrator of the navigation flights (``tcbf_drake.flight.fly``): the same RK3 with a
#: fixed 2 ms step. In the closed loop every step is cut at a 2 ms control tick and error
#: control never shrinks a step below that, so the error-controlled scheme takes the same steps
#: and spends its extra derivative evaluations (3.4 per tick) on an error estimate; fixed-step
#: gives the same flight (positions within 1e-9 m of DEFAULT_SIMULATOR_CONFIG on forest_demo,
#: measured 6e-12; tests/test_speed_equivalence.py) for 3 evaluations per tick. Outside the
#: closed loop (tumbling, free fall) keep the error-controlled default.
FLIGHT_SIMULATOR_CONFIG = SimulatorConfig(
    integration_scheme="runge_kutta3",
    max_step_size=2e-3,
    use_error_control=False,
)


def make_simulator(diagram, config: SimulatorConfig = DEFAULT_SIMULATOR_CONFIG) -> Simulator:
    """A ``Simulator`` for ``diagram`` configured with ``config`` (default: the project's)."""
    sim = Simulator(diagram)
    ApplySimulatorConfig(config, sim)
    return sim
