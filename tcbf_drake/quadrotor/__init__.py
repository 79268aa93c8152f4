"""Σ2 of the paper: the quadrotor on SO(3), its rotor mixer and its parameters."""

from tcbf_drake.quadrotor.params import (
    QuadrotorParams,
    VehicleParameterError,
    load_vehicle,
    mixer_matrix,
)
from tcbf_drake.quadrotor.plant import (
    QuadrotorGeometry,
    QuadrotorPlant,
    QuadrotorPlant_,
    RotorMixer,
    quadrotor_dynamics,
)
from tcbf_drake.quadrotor.state import QuadrotorState

__all__ = [
    "QuadrotorGeometry",
    "QuadrotorParams",
    "QuadrotorPlant",
    "QuadrotorPlant_",
    "QuadrotorState",
    "RotorMixer",
    "VehicleParameterError",
    "load_vehicle",
    "mixer_matrix",
    "quadrotor_dynamics",
]
