"""tcbf-drake: transferred control barrier functions on Drake.

The method is Bousias, Stamouli, Tsiamis, Pappas, "On transferring safety certificates
across dynamical systems": a CBF ``b1`` designed on an abstract system Σ1 is transferred to a
concrete system Σ2 through a simulation function ``V``, a witness map ``Π`` and a margin ``φ``,
``b2(x2) = b1(Π(x2)) − φ(V(Π(x2), x2))`` (eq. 8), and enforced by a QP safety filter
(Algorithm 1).

Sub-packages
------------
``tcbf_drake.core``       the mathematics, independent of any system or LeafSystem.
``tcbf_drake.quadrotor``  Σ2 of the paper: ``QuadrotorPlant``, ``RotorMixer``, parameters.
``tcbf_drake.nominal``    RRT*, minimum snap, ``MinimumSnapSource``, SE(3) and LQR controllers.
``tcbf_drake.safety``     ``WitnessMapBlock`` and ``TcbfFilter`` LeafSystems.
"""

__version__ = "0.1.0"
