"""Default integrator of the project.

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


def make_simulator(diagram, config: SimulatorConfig = DEFAULT_SIMULATOR_CONFIG) -> Simulator:
    """A ``Simulator`` for ``diagram`` configured with ``config`` (default: the project's)."""
    sim = Simulator(diagram)
    ApplySimulatorConfig(config, sim)
    return sim
