"""The sink (``[sink]``, docs/dislocations.md "Sink"): a sphere that absorbs the loops leaving
it.  A loop is removed only once it lies wholly outside; the content stays exact (a closed
loop carries none), and the applied work the loop had done is kept in ``absorbed_work``,
which is the work -A n.sigma.b of the slipped area it had when it went."""

from __future__ import annotations

import math

import numpy as np
import pytest

import monge.solvers.dislocations as dd
from monge.case import load_case
from monge.driver import run
from monge.errors import CaseError
from monge.solvers.dislocations import measure
from monge.verification.dislocations import content_roundoff

MAT = {"shear_modulus": 1.0, "poisson_ratio": 0.3, "core_radius": 1.0, "drag": 1.0}
TAU = 0.1  # resolved shear on the glide loop: it expands


def _case(scheme: str, sink: dict | None, R: float = 6.0) -> dict:
    """A glide loop of radius R on (001), b = e_x, expanding under sigma_13 = -TAU, and a
    second, pinned loop (it stays, so the absorbed loop's content has a line to go to)."""
    loops = [{"kind": "glide", "radius": R, "normal": [0, 0, 1.0], "burgers": [1.0, 0, 0],
              "monopoles": 48},
             {"kind": "glide", "radius": 3.0, "center": [0, 0, 20.0], "normal": [0, 0, 1.0],
              "burgers": [1.0, 0, 0], "monopoles": 24, "pinned": True}]
    case = {"problem": "dislocations", "material": dict(MAT), "loops": loops,
            "loading": {"stress": [0, 0, 0, 0, -TAU, 0]},
            "transport": {"scheme": scheme}, "time": {"end": 1e9, "dt": 2.0},
            "output": {"vtk": False, "plot": False}}
    if sink is not None:
        case["sink"] = sink
    return case


def _slipped_area(x, xi) -> float:
    """|1/2 sum x x xi| of one planar loop."""
    return 0.5 * float(np.linalg.norm(np.cross(x, xi).sum(axis=0)))


@pytest.mark.parametrize("scheme", ["line-based", "line-free"])
def test_a_loop_that_leaves_the_sink_is_absorbed_with_its_content_and_work(scheme):
    """The expanding loop crosses the sphere of radius 9 about its centre; while any of it is
    inside it stays; once it is wholly outside it is removed in that step: one loop absorbed,
    the pinned loop left alone, the content exact through it, and ``absorbed_work`` the
    applied work of the loop's slipped area A at that moment (A >= pi 9^2: it lay outside)."""
    radius = 9.0
    model, st = dd.init(load_case(_case(scheme, {"radius": radius, "center": [0, 0, 0]})))
    pinned_x = st.x[st.pinned].copy()
    content0 = st.b.T @ st.xi
    for _ in range(200):
        prev = st
        st = dd.step(model, st, 2.0)
        c = st.b.T @ st.xi
        assert np.abs(c - content0).max() <= content_roundoff(st.b, st.xi) + content_roundoff(
            prev.b, prev.xi)
        if st.totals.absorbed:
            break
        # not absorbed while any of it is inside
        assert np.linalg.norm(st.x[~st.pinned], axis=1).min() <= radius
    assert st.totals.absorbed == 1
    assert np.all(st.pinned) and np.array_equal(st.x, pinned_x)  # only the pinned loop is left
    assert st.totals.absorbed_monopoles >= int((~prev.pinned).sum())
    assert st.totals.removed_content == 0.0
    # the loop went from the configuration of the previous step pushed forward: its area was
    # at least that of the sphere's circle, at most the next step's reach beyond it
    w_prev = dd.diagnostics(model, prev)["applied_work"]
    a_prev = _slipped_area(prev.x[~prev.pinned], prev.xi[~prev.pinned])
    w_loop = st.totals.absorbed_work
    assert w_loop > 0
    area = w_loop / TAU  # W = -A n.sigma.b = A tau b for this loop
    assert area >= math.pi * radius ** 2 * (1 - 1e-9)
    assert area >= a_prev * (1 - 1e-9)
    # (W = A tau b for this loop: the sign convention of applied_work)
    assert w_prev == pytest.approx(TAU * a_prev + dd.diagnostics(model, st)["applied_work"],
                                   rel=1e-9)


def test_a_loop_inside_the_sink_is_never_absorbed():
    """A sink far larger than the loop's reach in the run absorbs nothing, and the run is
    bitwise the run without a sink."""
    m1, s1 = dd.init(load_case(_case("line-based", {"radius": 500.0})))
    m2, s2 = dd.init(load_case(_case("line-based", None)))
    for _ in range(5):
        s1, s2 = dd.step(m1, s1, 2.0), dd.step(m2, s2, 2.0)
    assert s1.totals.absorbed == 0
    assert np.array_equal(s1.x, s2.x) and np.array_equal(s1.xi, s2.xi)


def test_outside_sphere_takes_whole_groups_without_pins():
    """Per group: removed only when every monopole is outside and none is held."""
    x = np.array([[10.0, 0, 0], [11, 0, 0], [5, 0, 0], [12, 0, 0], [0, 13, 0], [0, 14, 0]])
    lab = np.array([0, 0, 0, 1, 2, 2])
    held = np.array([False, False, False, False, True, False])
    dead = measure.outside_sphere(x, lab, held, [0, 0, 0], 8.0)
    assert dead.tolist() == [False, False, False, True, False, False]


@pytest.mark.parametrize("sink, key, words", [
    ({"radius": 0.0}, "sink.radius", "must be > 0"),
    ({"radius": 5.0, "center": [1.0, 2.0]}, "sink.center", ""),
    ({"radius": 5.0, "shape": "cube"}, "sink.shape", ""),
    ({"radius": 2.0, "center": [40.0, 0, 0]}, "sink.radius", "wholly outside"),
])
def test_bad_sink_keys_are_named(sink, key, words, tmp_path):
    with pytest.raises(CaseError) as err:
        load_case(_case("line-based", sink))
    assert err.value.key == key
    assert words in str(err.value)


def test_the_run_reports_the_absorbed_loops(tmp_path):
    """Through the driver: summary.json's final diagnostics carry the sink's totals."""
    case = _case("line-based", {"radius": 9.0})
    case["time"] = {"end": 80.0, "dt": 2.0}  # the loop leaves at t = 72
    summary = run(load_case(case), tmp_path)
    final = summary["final"]
    assert final["absorbed"] == 1 and final["absorbed_monopoles"] > 0
    assert final["absorbed_work"] > math.pi * 81 * TAU * (1 - 1e-9)
    assert final["burgers_content_drift"] <= 1e-12
