"""Random shape sets for the tests of the shapes' rows (one of each kind, rotated at random,
moving or not): shared by tests/test_shapes_acceleration.py and tests/test_shapes_paper.py."""

import numpy as np

from tcbf_drake.core.shapes import BOX, CAPSULE, CYLINDER, ELLIPSOID, HALFSPACE, SPHERE, ShapeSet

#: The ellipsoid's place in :func:`one_of_each`'s order (its curvature term is a lower bound).
ELLIPSOID_ROW = 4


def one_of_each(rng, moving=True, inflation=0.35):
    """A sphere, box, cylinder, capsule, ellipsoid and half-space at random places and
    rotations (with random constant velocities when ``moving``)."""
    kinds = [SPHERE, BOX, CYLINDER, CAPSULE, ELLIPSOID, HALFSPACE]
    R = [np.linalg.qr(rng.normal(size=(3, 3)))[0] for _ in kinds]
    R = [r * np.sign(np.linalg.det(r)) for r in R]
    dims = [[0.4, 0, 0], [0.3, 0.5, 0.8], [0.3, 0.6, 0], [0.2, 0.7, 0], [0.3, 0.5, 0.4],
            [0, 0, 0]]  # fmt: skip
    vel = rng.normal(size=(len(kinds), 3)) if moving else None
    return ShapeSet(kinds, rng.uniform(3, 7, (len(kinds), 3)), R, dims, inflation=inflation,
                    velocities=vel)  # fmt: skip
