"""Safety systems: the witness-map block and the tCBF-QP filter."""

from tcbf_drake.safety.filter import FilterConfig, TcbfFilter, rotor_polytope
from tcbf_drake.safety.witness_block import WitnessMapBlock

__all__ = ["FilterConfig", "TcbfFilter", "WitnessMapBlock", "rotor_polytope"]
