"""The transfer mathematics of the paper, independent of any Drake LeafSystem.

Modules::

    systems     control-affine system descriptions Σ1, Σ2 (float and AutoDiffXd).
    simulation  simulation functions ``V`` (Def. 2; Lyapunov construction of Sec. 4.1).
    witness     witness maps ``Π`` (eq. 4) with ``DΠ`` (Appendix A).
    margins     margins ``φ`` (Assumption 2, Theorem 2, Prop. 1, Appendix E) and a checker.
    barriers    abstract barriers ``b1`` for spherical obstacles (Sec. 4.2).
    transfer    the transferred barrier ``b2`` (eq. 8), mismatch ``δ`` (Def. 4), QP rows (eq. 19).
    instances   the paper's pair (double integrator → quadrotor) and a second pair
                (single integrator → unicycle).
"""

from tcbf_drake.core.barriers import SphereDistanceCBF, SphereExponentialCBF
from tcbf_drake.core.margins import (
    Assumption2Report,
    ComparisonOdeMargin,
    LinearMargin,
    Margin,
    PicardMargin,
    Prop1Margin,
    check_assumption2,
)
from tcbf_drake.core.simulation import (
    LyapunovSimulationFunction,
    NotHurwitzError,
    SimulationFunction,
    UserSimulationFunction,
)
from tcbf_drake.core.systems import ControlAffineSystem, double_integrator, single_integrator
from tcbf_drake.core.transfer import TransferEvaluation, TransferredBarrier
from tcbf_drake.core.witness import (
    ClosedFormWitnessMap,
    NumericalWitnessMap,
    WitnessMap,
    WitnessMapError,
)

__all__ = [
    "Assumption2Report",
    "ClosedFormWitnessMap",
    "ComparisonOdeMargin",
    "ControlAffineSystem",
    "LinearMargin",
    "LyapunovSimulationFunction",
    "Margin",
    "NotHurwitzError",
    "NumericalWitnessMap",
    "PicardMargin",
    "Prop1Margin",
    "SimulationFunction",
    "SphereDistanceCBF",
    "SphereExponentialCBF",
    "TransferEvaluation",
    "TransferredBarrier",
    "UserSimulationFunction",
    "WitnessMap",
    "WitnessMapError",
    "check_assumption2",
    "double_integrator",
    "single_integrator",
]
