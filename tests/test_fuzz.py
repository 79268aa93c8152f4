"""Property-based fuzzing (hypothesis) of the scenario loader and the filter tick, fast profile
(the long profile is ``python -m benchmarks.fuzz``). See :mod:`tcbf_drake.fuzzing`."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tcbf_drake import fuzzing as F

FAST = settings(
    max_examples=120,
    deadline=None,
    derandomize=True,  # the suite is reproducible; the long profile draws fresh examples
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)


@FAST
@given(
    st.lists(
        st.tuples(st.integers(0, len(F.FIELDS) - 1), st.integers(0, len(F.HOSTILE_VALUES) - 1)),
        min_size=1,
        max_size=3,
    )
)
def test_scenario_loader_rejects_or_builds(tmp_path_factory, mutations):
    path = tmp_path_factory.mktemp("fuzz") / "s.yaml"
    path.write_text(F.mutated_scenario(mutations))
    assert F.check_scenario(path) in ("rejected", "accepted")


def test_unmutated_base_is_accepted(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text(F.mutated_scenario([]))
    assert F.check_scenario(path) == "accepted"


@pytest.fixture(scope="module")
def filters():
    return F.filters_for_each_formulation()


@FAST
@given(seed=st.integers(0, 2**32 - 1), p=st.sampled_from([0.0, 0.02, 0.2, 1.0]))
def test_filter_tick_never_raises_and_stays_finite(filters, seed, p):
    rng = np.random.default_rng(seed)
    x, u, a, u_prev = F.hostile_tick(rng, p)
    for filt in filters.values():
        F.check_tick(filt, x, u, a, u_prev)


def test_check_tick_would_catch_a_non_finite_output(filters):
    """The property can fail: a filter returning NaN is caught."""

    class Broken:
        def filter(self, *args):
            out = filters["paper"].filter(*args)
            out["u_safe"] = out["u_safe"] * np.nan
            return out

    x, u, a, u_prev = F.hostile_tick(np.random.default_rng(0), 0.0)
    with pytest.raises(AssertionError, match="non-finite output 'u_safe'"):
        F.check_tick(Broken(), x, u, a, u_prev)


def test_non_finite_qp_data_never_reaches_drake(filters):
    """Found by the long fuzz profile: a tangent cut with a non-finite gradient reached
    ``LinearConstraint::UpdateCoefficients``, which aborts the whole process (a C++ assertion,
    not an exception). Now the QP refuses non-finite data and the cut is not added."""
    filt = filters["backstep"]
    A = np.full((filt.N, 4), np.nan)
    qp = filt._qp
    assert qp.hard.solve(qp.solver, qp.opts, np.zeros(4), A, np.zeros(filt.N)) == (None, None)
    assert qp.hard.solve(
        qp.solver,
        qp.opts,
        np.array([1e308, 0, 0, 0]),
        np.zeros((filt.N, 4)),
        np.zeros(filt.N),
    ) == (None, None)

    def nan_cut(w):
        return np.full(filt.N, -1.0), np.full((filt.N, 4), np.nan)

    A0, b0 = np.zeros((filt.N, 4)), np.zeros(filt.N)
    A1, b1, added = filt._qp.add_cuts(nan_cut, np.zeros(4), A0, b0)
    assert not added and A1 is A0 and b1 is b0


def test_least_distance_with_non_finite_data_fails_instead_of_raising():
    """Found by the long fuzz profile (1 tick in 10⁶): SciPy's NNLS raised ValueError on an
    overflowed row, and the error escaped the filter tick."""
    from tcbf_drake.safety import ldp

    C = np.array([[1.0, 0.0], [np.inf, 1.0]])
    assert ldp.project(np.zeros(2), C, np.zeros(2)) == (None, ldp.FAILED)
    assert ldp.project(np.array([1e308, 0.0]), np.eye(2) * 1e308, np.ones(2))[1] == ldp.FAILED


def test_check_tick_would_catch_a_fallback_output_outside_the_rotor_box(filters):
    """The property can fail: a fallback tick returning 10⁶ N is caught."""

    class Outside:
        input_box = filters["braking"].input_box

        def filter(self, *args):
            out = filters["braking"].filter(*args)
            out["u_safe"] = np.array([1e6, 0.0, 0.0, 0.0])
            out["status"] = 2.0
            return out

    x, u, a, u_prev = F.hostile_tick(np.random.default_rng(0), 0.0)
    with pytest.raises(AssertionError, match="outside the input box"):
        F.check_tick(Outside(), x, u, a, u_prev)


def test_a_fallback_for_an_absurd_nominal_is_inside_the_rotor_box(filters):
    """A 10²⁰ N nominal thrust (no ``a_nom``) on a plain state: every formulation falls back
    and still returns an input inside the rotor box (what the mixer could apply)."""
    x, _, _, u_prev = F.hostile_tick(np.random.default_rng(1), 0.0)
    for name, filt in filters.items():
        out = filt.filter(x, np.array([1e20, 0.0, 0.0, 0.0]), None, u_prev)
        T, lo, hi = filt.input_box
        w = T @ out["u_safe"]
        assert out["status"] == 2.0, name
        assert np.all(w >= lo - 1e-9) and np.all(w <= hi * (1 + 1e-12)), (name, w)


def test_every_output_is_inside_the_rotor_box_and_an_inside_one_passes_bit_for_bit(filters):
    """Hover with a yaw command beyond the rotor limits (two rotors past ω²_max, two below 0;
    the thrust and the attitude untouched, so the rows hold: the acceleration formulation
    passed such commands on, 8079 of 25 000 fuzzed ticks): the output is the actuators' clip,
    ``T⁻¹ clip(T u_nom)``, the intervention says by how much; hover itself passes bit for bit
    (issue 28)."""
    from tcbf_drake.scenario import load_scenario

    params = load_scenario("forest_demo").vehicle_params()
    x = np.zeros(18)
    x[0:3] = [1.0, 5.0, 2.0]  # at the start of forest_demo, far from every obstacle
    x[6:15] = np.eye(3).reshape(9)
    hover = np.array([params.mass * params.gravity, 0.0, 0.0, 0.0])
    for name, filt in filters.items():
        T, lo, hi = filt.input_box
        Tinv = np.linalg.inv(T)
        out = filt.filter(x, hover.copy(), None, hover.copy())
        assert out["status"] == 0.0 and np.array_equal(out["u_safe"], hover), name
        w = T @ hover + 1.2 * hi * np.array([1.0, -1.0, 1.0, -1.0])  # a yaw pattern
        beyond = Tinv @ w
        given = beyond.copy()
        out = filt.filter(x, given, None, hover.copy())
        assert np.array_equal(given, beyond), name  # the caller's array is left as it was
        got = T @ out["u_safe"]
        assert np.all(got >= lo - 1e-9) and np.all(got <= hi * (1 + 1e-12)), (name, got)
        if out["status"] == 0.0 and name in ("acceleration", "braking"):
            expected = Tinv @ np.clip(w, lo, hi)
            np.testing.assert_allclose(out["u_safe"], expected, rtol=1e-9, atol=1e-9)
            assert out["intervention"] == pytest.approx(np.linalg.norm(expected - beyond))


def test_the_compiled_and_the_reference_paths_agree_on_hostile_ticks(filters):
    """Issue 28: on the fuzzer's states (NaN, inf, huge entries, attitudes off SO(3)) the
    compiled whole tick and the fast paths, and the reference path (``fast_paths`` off), give
    the same status and the same output, for every formulation (to 1e-4: the backstep QP's
    solvers agree to their tolerances, ~1e-5 N); neither raises."""
    import dataclasses

    from tcbf_drake.safety.filter import TcbfFilter

    rng = np.random.default_rng(5)
    for name, filt in filters.items():
        twin = TcbfFilter(filt.formulation, input_box=filt.input_box,
                          config=dataclasses.replace(filt.config, fast_paths=False))  # fmt: skip
        for k in range(200):
            x, u, a, u_prev = F.hostile_tick(rng, float(rng.choice([0.0, 0.02, 0.2])))
            fast, ref = filt.filter(x, u, a, u_prev), twin.filter(x, u, a, u_prev)
            assert fast["status"] == ref["status"], (name, k)
            np.testing.assert_allclose(fast["u_safe"], ref["u_safe"], rtol=1e-4, atol=1e-4,
                                       err_msg=f"{name} tick {k}")  # fmt: skip
