"""The line-free scheme (``[transport] scheme = "line-free"``): the seeds' method of monopoles
with every monopole a node, remeshing and topology changes on the measure
(monge.solvers.dislocations.measure), and the case keys that came with it.

Independent references: the line-based scheme on the same glide loop (which the
glide-loop growth test of test_dislocations.py checks against the reference self-force), exact
sums of line elements for the measure operations (the content sum_a b_a (x) xi_a, bounded by the
worst-case round-off of its floating-point sum), and Frank's b^2 rule.  No expected number comes
from the solver's own output.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import monge.solvers.dislocations as dd
from monge.case import load_case
from monge.cli import main as cli_main
from monge.core.lines import circular_loop, cycles, line_order, straight_chain
from monge.errors import CaseError
from monge.solvers.dislocations import measure as ms
from monge.solvers.dislocations.elasticity import DEFAULT_KERNEL
from monge.solvers.dislocations.interactions import FarFieldKernel, supports_far_field
from monge.verification import dislocations as vd
from monge.verification.dislocations import content_roundoff

MAT = {"shear_modulus": 1.0, "poisson_ratio": 0.3, "core_radius": 1.0, "drag": 1.0}


def loop_radius(st) -> float:
    """Radius of the circle with the slipped area |1/2 sum x x xi| (one loop)."""
    return math.sqrt(0.5 * np.linalg.norm(np.cross(st.x, st.xi).sum(axis=0)) / math.pi)


def glide_case(scheme, radius=10.0, n=128, sigma13=-0.1, loops=None, **transport):
    loops = loops or [{"kind": "glide", "radius": radius, "normal": [0.0, 0.0, 1.0],
                       "burgers": [1.0, 0.0, 0.0], "monopoles": n}]
    return {"problem": "dislocations", "name": "t", "material": dict(MAT), "loops": loops,
            "loading": {"stress": [0.0, 0.0, 0.0, 0.0, sigma13, 0.0]},
            "transport": {"scheme": scheme, **transport}, "time": {"end": 1.0, "dt": 5.0},
            "output": {"vtk": False, "plot": False}}


def lines(st, reach=1.5) -> int:
    """The number of lines of the measure: clusters of one Burgers vector whose monopoles lie
    within ``reach`` (1.5 max_spacing) of each other."""
    return int(np.unique(ms.clusters(st.x, st.b, reach)).size)


# ---------------------------------------------------------------------------------------------
# the measure operations: exact content
# ---------------------------------------------------------------------------------------------
def test_reconnection_of_two_antiparallel_lines_cancels_them_and_keeps_the_content():
    """Two straight lines of one Burgers vector and opposite sense, 0.2 apart: every pair
    annihilates; what is left are the two bridges that join the lines at their ends (the
    inner bridges cancel exactly), and the content is the one before, to round-off."""
    x1, b1, xi1 = straight_chain([5, 0, 0], [1, 0, 0], 10.0, [1.0, 0, 0], 20)
    x2, b2, xi2 = straight_chain([5, 0.2, 0], [-1, 0, 0], 10.0, [1.0, 0, 0], 20)
    x, b, xi = np.vstack([x1, x2]), np.vstack([b1, b2]), np.vstack([xi1, xi2])
    c0 = b.T @ xi
    x1_, b1_, xi1_, _, n = ms.reconnect(x, b, xi, {"pinned": np.zeros(40, bool)}, 0.5)
    assert n == 20
    np.testing.assert_allclose(b1_.T @ xi1_, c0, rtol=0, atol=2 * content_roundoff(b, xi))
    big = np.linalg.norm(xi1_, axis=1) > 1e-12
    assert big.sum() == 2  # the two end bridges, across the lines, 0.2 long
    np.testing.assert_allclose(np.abs(xi1_[big, 1]), 0.2, rtol=1e-12)
    np.testing.assert_allclose(xi1_[big, 0], 0.0, atol=1e-12)


def test_a_pair_reconnects_once_and_not_back():
    """The bridges of a reconnection are separated by the pair's length and are as long as
    its separation: they do not satisfy the capture rule (separation below the mean length)
    that made them, so a second pass changes nothing."""
    x = np.array([[0.0, 0, 0], [0.0, 0.2, 0]])
    xi = np.array([[0.6, 0, 0], [-0.6, 0, 0]])
    b = np.tile([1.0, 0, 0], (2, 1))
    arr = {"pinned": np.zeros(2, bool)}
    x1, b1, xi1, arr1, n1 = ms.reconnect(x, b, xi, arr, 0.5)
    x2, b2, xi2, _, n2 = ms.reconnect(x1, b1, xi1, arr1, 0.5)
    assert (n1, n2) == (1, 0)
    np.testing.assert_array_equal(xi2, xi1)
    np.testing.assert_allclose(b1.T @ xi1, b.T @ xi, rtol=0, atol=2 * content_roundoff(b, xi))


def _pair_at(angle_deg, gap, length=0.3):
    """Two monopoles of one Burgers vector, their tangents ``angle_deg`` apart, ``gap`` apart
    across the bisector of their tangents (the two branches of a cusp that closes)."""
    h = math.radians(180.0 - angle_deg) / 2  # t_a . t_c = -cos 2h = cos(angle)
    ta, tc = np.array([math.cos(h), -math.sin(h), 0]), np.array([-math.cos(h), -math.sin(h), 0])
    x = np.array([[0.0, 0.5 * gap, 0], [0.0, -0.5 * gap, 0]])
    xi = length * np.stack([ta, tc])
    return x, np.tile([1.0, 0, 0], (2, 1)), xi, {"pinned": np.zeros(2, bool)}


def test_the_branches_of_a_closing_cusp_reconnect_at_an_angle():
    """Two branches of one line that close on each other at 120 degrees (t_a . t_c = -0.5,
    the cusp of a loop just emitted by a Frank-Read source) reconnect like antiparallel lines:
    their two bridges b_1 + b_2 = rho keep the content, each runs from the tail of one element
    to the head of the other (x_a - xi_a / 2 -> x_c + xi_c / 2: the lines exchange partners),
    and a second pass leaves the bridges alone.  Two lines 100 degrees apart do not reconnect
    (t_a . t_c = -0.17)."""
    x, b, xi, arr = _pair_at(120.0, 0.18)
    x1, b1, xi1, arr1, n1 = ms.reconnect(x, b, xi, arr, 0.5)
    assert n1 == 1 and x1.shape[0] == 2
    np.testing.assert_allclose(b1.T @ xi1, b.T @ xi, rtol=0, atol=2 * content_roundoff(b, xi))
    tails = {tuple(np.round(p, 12)) for p in x1 - 0.5 * xi1}
    heads = {tuple(np.round(p, 12)) for p in x1 + 0.5 * xi1}
    ends_in = {tuple(np.round(p, 12)) for p in (x[0] - 0.5 * xi[0], x[1] - 0.5 * xi[1])}
    ends_out = {tuple(np.round(p, 12)) for p in (x[0] + 0.5 * xi[0], x[1] + 0.5 * xi[1])}
    assert tails == ends_in and heads == ends_out
    assert ms.reconnect(x1, b1, xi1, arr1, 0.5)[4] == 0
    assert ms.reconnect(*_pair_at(100.0, 0.18), 0.5)[4] == 0


def test_a_pair_whose_bridges_would_reconnect_back_is_left_alone():
    """At 110 degrees and a separation of 0.9 of its mean length (0.27 against 0.3) a pair is
    in the capture rule, but its two bridges (0.25 apart, 0.44 and 0.10 long, antiparallel)
    would be in it too, and the next pass would undo the first: the pair is left as it is.
    Closer (0.09) it reconnects, once."""
    far = _pair_at(110.0, 0.27)
    assert ms.reconnect(*far, 0.5)[4] == 0
    x1, b1, xi1, arr1, n1 = ms.reconnect(*_pair_at(110.0, 0.09), 0.5)
    assert n1 == 1 and ms.reconnect(x1, b1, xi1, arr1, 0.5)[4] == 0


@pytest.mark.parametrize("op", ["split", "merge"])
def test_splits_and_merges_on_the_measure_conserve_the_content(op):
    x, b, xi = circular_loop([0, 0, 0], [0, 0, 1], 6.0, [1.0, 0, 0], 40 if op == "split" else 200)
    arr = {"pinned": np.zeros(x.shape[0], bool)}
    if op == "split":
        x1, b1, xi1, _, n = ms.split_long(x, b, xi, arr, 0.8, 0.24)
        assert n == 40 and np.linalg.norm(xi1, axis=1).max() <= 0.8
        # the halves follow the line: all at one distance from the centre (the curvature
        # from the neighbours' tangents is the same everywhere on a circle), within the
        # chord error l^2 / (8 R) of the circle the monopoles sat on
        r0, r1 = np.linalg.norm(x, axis=1), np.linalg.norm(x1, axis=1)
        assert np.ptp(r1) < 1e-10 * r0[0]
        assert abs(r1[0] - r0[0]) < np.linalg.norm(xi[0]) ** 2 / (8 * 6.0)
    else:
        x1, b1, xi1, _, n = ms.merge_short(x, b, xi, arr, 0.3, 1.0)
        assert n > 0 and x1.shape[0] == x.shape[0] - n
    np.testing.assert_allclose(b1.T @ xi1, b.T @ xi, rtol=0,
                               atol=2 * content_roundoff(b, xi) + 2 * content_roundoff(b1, xi1))
    if op == "split":  # and the slipped area, sum xi x x (the work of a uniform stress)
        np.testing.assert_allclose(np.cross(xi1, x1).sum(axis=0), np.cross(xi, x).sum(axis=0),
                                   rtol=0, atol=1e-12)


def test_junctions_follow_franks_rule_and_keep_the_content():
    """BCC: 1/2[111] + 1/2[1-1-1] = [100] lowers the line energy (|b3|^2 = 1 a0^2 against
    3/4 + 3/4), 1/2[111] + 1/2[11-1] = [110] does not (2 against 3/2): Frank (1949), Hirth &
    Lothe §10-2.  Two parallel lines 0.2 apart zip into the first junction only."""
    a0 = 2 / math.sqrt(3)
    b1 = 0.5 * a0 * np.array([1.0, 1, 1])
    for b2, forms in ((0.5 * a0 * np.array([1.0, -1, -1]), True),
                      (0.5 * a0 * np.array([1.0, 1, -1]), False)):
        assert bool(ms.frank_favourable(b1[None], b2[None])[0]) is forms
        xa, _, xia = straight_chain([0, 0, 0], [0, 0, 1], 5.0, b1, 10)
        xb, _, xib = straight_chain([0.2, 0, 0], [0, 0, 1], 5.0, b2, 10)
        x = np.vstack([xa, xb])
        b = np.vstack([np.tile(b1, (10, 1)), np.tile(b2, (10, 1))])
        xi = np.vstack([xia, xib])
        b, xi = ms.canonical(b, xi)
        x1, b1_, xi1, _, n = ms.zip_junctions(x, b, xi, {"pinned": np.zeros(20, bool)}, 0.5)
        assert (n == 10) is forms and (n == 0) is not forms
        np.testing.assert_allclose(b1_.T @ xi1, b.T @ xi, rtol=0,
                                   atol=4 * content_roundoff(b, xi))
        if forms:
            np.testing.assert_allclose(np.unique(b1_, axis=0), [[a0, 0, 0]], rtol=1e-15)


def test_collapsed_clusters_are_removed_with_their_content_kept():
    """A loop smaller than the collapse length goes; its sum of line elements (round-off for a
    closed loop) is given to the nearest monopole of its Burgers vector left."""
    xa, ba, xia = circular_loop([0, 0, 0], [0, 0, 1], 1.0, [1.0, 0, 0], 12)
    xb, bb, xib = circular_loop([20, 0, 0], [0, 0, 1], 6.0, [1.0, 0, 0], 60)
    xia = xia + 1e-3  # an open remnant: its content must not be lost
    x, b, xi = np.vstack([xa, xb]), np.vstack([ba, bb]), np.vstack([xia, xib])
    x1, b1, xi1, _, n, lost = ms.remove_collapsed(x, b, xi, {"pinned": np.zeros(72, bool)},
                                                  2 * math.pi * 2.0, 2.0)
    assert n == 12 and x1.shape[0] == 60 and lost == 0.0
    np.testing.assert_allclose(b1.T @ xi1, b.T @ xi, rtol=0, atol=2 * content_roundoff(b, xi))


def test_each_removed_cluster_gives_its_content_to_the_survivor_nearest_to_it():
    """Two open pieces of debris (three monopoles each) at the two ends of a long loop: each
    one's sum of line elements goes to the survivor nearest to that piece, not both to the
    survivor nearest to their common centre (which put the debris of a Frank-Read source's two
    pins on its apex); the content stays exact."""
    xl, bl, xil = circular_loop([0, 0, 0], [0, 0, 1], 20.0, [1.0, 0, 0], 120)
    pieces = []
    for y in (-30.0, 30.0):
        xp = np.array([[0.0, y, 0], [0.5, y, 0], [1.0, y, 0]])
        pieces.append((xp, np.tile(bl[0], (3, 1)), np.tile([0.4, 0.0, 0.0], (3, 1))))
    x = np.vstack([xl] + [p[0] for p in pieces])
    b = np.vstack([bl] + [p[1] for p in pieces])
    xi = np.vstack([xil] + [p[2] for p in pieces])
    x1, b1, xi1, _, n, lost = ms.remove_collapsed(x, b, xi, {"pinned": np.zeros(126, bool)},
                                                  5.0, 2.0)
    assert n == 6 and x1.shape[0] == 120 and lost == 0.0
    np.testing.assert_allclose(b1.T @ xi1, b.T @ xi, rtol=0, atol=2 * content_roundoff(b, xi))
    changed = np.flatnonzero(np.any(xi1 != xil, axis=1))
    assert changed.size == 2  # one survivor per piece, the two at y = -+20, next to them
    for a in changed:
        assert abs(abs(x1[a, 1]) - 20.0) < 0.1
        np.testing.assert_allclose(xi1[a] - xil[a], [1.2, 0, 0], rtol=0, atol=1e-15)


def test_a_removed_bridge_closes_the_line_it_was_cut_from_rather_than_the_nearest():
    """The bridge of a reconnection that joined no line (two monopoles) is removed; its
    content goes to the line open by about the opposite (a loop with a gap of one chord), not
    to a closed line that happens to be nearer: the open line then closes to round-off, the
    closed one is untouched, and the content stays exact (docs/dislocations.md, "Repeated
    emission": the emitted loops stayed open by their bridge at the pinch-off)."""
    xo, bo, xio = circular_loop([0, 0, 0], [0, 0, 1], 10.0, [1.0, 0, 0], 60)
    gap = xio[0].copy()
    xo, bo, xio = xo[1:], bo[1:], xio[1:]  # open by -gap
    xc, bc, xic = circular_loop([0, 0, 0], [0, 0, 1], 10.0, [1.0, 0, 0], 60)
    xc = xc + [12.0, 0.0, 0.0]  # closed, and nearer to the bridge than the gap's ends are
    xp = np.array([[16.0, 3.0, 0.0], [16.0, 3.5, 0.0]])
    x = np.vstack([xo, xc, xp])
    b = np.vstack([bo, bc, np.tile(bo[0], (2, 1))])
    xi = np.vstack([xio, xic, np.tile(0.5 * gap, (2, 1))])
    labels = np.concatenate([np.zeros(59, np.int64), np.ones(60, np.int64), [2, 2]])
    x1, b1, xi1, _, n, lost = ms.remove_collapsed(x, b, xi, {"pinned": np.zeros(121, bool)},
                                                  2 * math.pi * 2.0, 2.0, labels=labels)
    assert n == 2 and lost == 0.0
    np.testing.assert_allclose(b1.T @ xi1, b.T @ xi, rtol=0, atol=2 * content_roundoff(b, xi))
    assert np.linalg.norm(xi1[:59].sum(axis=0)) < 8 * content_roundoff(b, xi)
    np.testing.assert_array_equal(xi1[59:], xic)


def test_the_open_content_shows_a_gap_that_the_weak_closedness_cannot():
    """diagnostics' open_content: the largest |sum b (x) xi| over the networks, zero to
    round-off for a closed loop, a junction network and two loops of opposite Burgers vectors
    side by side, and the missing chord where a loop has a gap."""
    from types import SimpleNamespace

    from monge.solvers.dislocations.fields import open_content

    x, b, xi = circular_loop([0, 0, 0], [0, 0, 1], 10.0, [1.0, 0, 0], 60)
    x2, b2, xi2 = circular_loop([25, 0, 0], [0, 0, 1], 10.0, [-1.0, 0, 0], 60)
    # a junction network between P = (0, -25) and Q = (0, -15): b1 and b2 from P to Q, their
    # sum b3 = b1 + b2 from Q back to P (each node balances)
    mid, up = np.array([0.0, -20.0, 0.0]), np.array([0.0, 1.0, 0.0])
    arms = [straight_chain(mid, up, 10.0, bv, 10) for bv in ([1.0, 0, 0], [0.0, 1.0, 0])]
    xj, bj, xij = straight_chain(mid, -up, 10.0, [1.0, 1.0, 0], 10)
    net = SimpleNamespace(x=np.vstack([x, x2, xj] + [a[0] for a in arms]),
                          b=np.vstack([b, b2, bj] + [a[1] for a in arms]),
                          xi=np.vstack([xi, xi2, xij] + [a[2] for a in arms]))
    tol = 64 * content_roundoff(net.b, net.xi)
    assert open_content(net, 1.5) < tol
    gap = SimpleNamespace(x=x[1:], b=b[1:], xi=xi[1:])
    np.testing.assert_allclose(open_content(gap, 1.5), np.linalg.norm(xi[0]), rtol=1e-12)


# ---------------------------------------------------------------------------------------------
# dynamics
# ---------------------------------------------------------------------------------------------
def test_line_free_glide_loop_agrees_with_the_line_based_scheme():
    """The expanding glide loop (R0 = 10 a, resolved shear 0.1 mu, about twice critical) on
    both schemes, 32 steps of dt = 5 to R ~ 21 a, through the line-free splits (every monopole
    of the loop halved at once): R(t) and the energy agree within 1 % at every step (measured:
    6e-5 and 2e-4), and the line-free invariants stay at round-off."""
    runs = {}
    for scheme in ("line-based", "line-free"):
        model, st = dd.init(load_case(glide_case(scheme)))
        out = []
        for _ in range(32):
            st = dd.step(model, st, 5.0)
            out.append((loop_radius(st), st.energy))
            if scheme == "line-free":
                d = dd.diagnostics(model, st)
                assert d["burgers_content_drift"] <= 40 * content_roundoff(st.b, st.xi)
                assert d["closedness_residual"] < 1e-12
        runs[scheme] = (np.array(out), dd.diagnostics(model, st))
    (ref, _), (lf, d) = runs["line-based"], runs["line-free"]
    assert ref[-1, 0] > 20.0
    np.testing.assert_allclose(lf[:, 0], ref[:, 0], rtol=1e-2)
    np.testing.assert_allclose(lf[:, 1], ref[:, 1], rtol=1e-2)
    assert d["splits"] > 0 and d["nodes"] == d["monopoles"]  # every monopole is a node


@pytest.mark.long  # about 4 min of one core (167 s line-free, 55 s line-based on two)
def test_the_long_glide_loop_on_the_default_scheme_agrees_with_the_line_based_one(tmp_path):
    """examples/glide_loop_long.toml (to R = 210 a, 440 steps) with its scheme left to the
    default (line-free, every transport key at its default) against the example as shipped
    (line-based): the loop's length and energy within 1 % at every snapshot (issue 18's
    agreement; measured 2.0e-4 and 2.8e-4), and the line-free content and closedness at
    round-off throughout (docs/dislocations.md "Line-free as the default")."""
    from monge.driver import run

    data = load_case("examples/glide_loop_long.toml").data
    runs = {}
    for scheme, transport in (("line-based", data["transport"]), ("line-free", {})):
        s = run(load_case({**data, "transport": transport,
                           "output": {"every": 40, "vtk": False, "plot": False}}),
                out=tmp_path / scheme)
        assert s["status"] == "completed"
        runs[scheme] = s["history"]  # every 40 steps, the last at time.end
    ref, lf = runs["line-based"], runs["line-free"]
    assert len(ref) == len(lf) == 12 and ref[-1]["line_length"] > 2 * math.pi * 200
    gamma = vd.gamma_n
    for a, b in zip(lf, ref, strict=True):
        assert a["line_length"] == pytest.approx(b["line_length"], rel=1e-2)
        assert a["energy"] == pytest.approx(b["energy"], rel=1e-2)
        bmax = max(np.linalg.norm(v) for v in a["burgers_vectors"])
        bound = (1 + a["step"]) * gamma(a["monopoles"]) * bmax * a["line_length"]
        assert a["burgers_content_drift"] <= bound
        assert a["closedness_residual_relative"] <= gamma(a["monopoles"])


# ---------------------------------------------------------------------------------------------
# cases
# ---------------------------------------------------------------------------------------------
def test_defaults_and_the_interactions_table():
    case = load_case(glide_case("line-free"))
    assert case.transport.scheme == "line-free" and case.transport.shape == "gaussian"
    assert case.interactions.far_field == "auto" and case.interactions.tolerance == 1e-6
    assert load_case(glide_case("line-based")).transport.shape == "lme"
    data = glide_case("line-free")
    data["interactions"] = {"far_field": "tree", "tolerance": 1e-4}
    model, _ = dd.init(load_case(data))
    if supports_far_field():
        assert isinstance(model.kernel, FarFieldKernel)
        assert (model.kernel.far_field, model.kernel.tolerance) == ("tree", 1e-4)
    else:  # until the elasticity functions take far_field=: the direct sum
        assert model.kernel is DEFAULT_KERNEL
    data["interactions"] = {"far_field": "direct"}
    assert dd.init(load_case(data))[0].kernel is DEFAULT_KERNEL


BCC = {"slip_systems": "bcc-110"}


@pytest.mark.parametrize("override, key", [
    ("interactions.tolerance=0", "interactions.tolerance"),
    ("interactions.tolerance=1.5", "interactions.tolerance"),
    ("interactions.far_field=\"fmm\"", "interactions.far_field"),
    ("interactions.leaf=3", "interactions.leaf"),
    ("transport.scheme=\"free\"", "transport.scheme"),
    ("transport.capture_radius=0", "transport.capture_radius"),
    ("transport.resync=0.5", "transport.resync"),  # the line-based scheme re-spaces instead
    ("transport.resync=2", "transport.resync"),
    ("transport.smooth=0.5", "transport.smooth"),  # line-free only, as resync
    ("transport.smooth=-1", "transport.smooth"),
    ("transport.closure_metric=0", "transport.closure_metric"),
    ("transport.closure_metric=3", "transport.closure_metric"),
    # not a BCC lattice vector: 2 b / a0 = [-0.8, 0.8, 0.8]
    ("loops.0.burgers=[-0.4618802153517006, 0.4618802153517006, 0.4618802153517006]",
     "loops.0.burgers"),
    # mixed parity: 2 b / a0 = [2, 1, 1] (b in the plane (0 -1 1) of the first loop)
    ("loops.0.burgers=[1.1547005383792515, 0.5773502691896258, 0.5773502691896258]",
     "loops.0.burgers"),
    ("crystal.lattice_parameter=-1", "crystal.lattice_parameter"),
    ("loops.0.monopoles=10000000000000", "loops.0.monopoles"),
])
def test_bad_input_is_a_case_error_naming_the_key(override, key, tmp_path, capsys):
    with pytest.raises(CaseError) as err:
        load_case("examples/bcc_grain.toml", [override])
    assert err.value.key == key
    code = cli_main(["run", "examples/bcc_grain.toml", "--set", override, "--out",
                     str(tmp_path), "--quiet"])
    assert code == 2 and key in capsys.readouterr().err


def test_memory_refusal_says_how_much_it_needs():
    with pytest.raises(CaseError, match=r"need at least .*B of memory"):
        load_case("examples/bcc_grain.toml", ["loops.0.monopoles=10000000000000"])


def test_lattice_parameter_belongs_to_bcc_only():
    case = glide_case("line-free")
    case["crystal"] = {"lattice_parameter": 1.0}
    with pytest.raises(CaseError) as err:
        load_case(case)
    assert err.value.key == "crystal.lattice_parameter"
    case["crystal"] = {"slip_systems": "bcc-110", "lattice_parameter": 2.0}
    case["loops"][0]["burgers"] = [1.0, 1.0, 1.0]  # (a0/2)[111] for a0 = 2
    case["loops"][0]["normal"] = [1.0, -1.0, 0.0]
    assert load_case(case).crystal.lattice_parameter == 2.0


def test_two_coplanar_glide_loops_coalesce():
    """Two glide loops of one Burgers vector on one plane, 2 a apart, expanding under twice
    their critical stress: where they meet, their lines are two straight dislocations of
    opposite sign on one glide plane; they attract, meet and annihilate (the reconnection of
    monge.solvers.dislocations.measure), and the two loops become one.  Independent check of
    the topology: the lines recovered from the cloud (monge.core.lines.line_order, which the
    line-free step never uses) are two closed cycles before and one closed cycle through every
    monopole after.  Through the event the Burgers content and the weak closedness stay at
    round-off, and no monopole is left where the lines cancelled."""
    R, gap = 8.0, 2.0
    loops = [{"kind": "glide", "radius": R, "center": [s * (R + gap / 2), 0.0, 0.0],
              "normal": [0.0, 0.0, 1.0], "burgers": [1.0, 0.0, 0.0], "monopoles": 100}
             for s in (-1, 1)]
    case = glide_case("line-free", loops=loops)
    case["solver"] = {"max_iter": 300}  # failed trial steps (non-convex at large dt) fail fast
    model, st = dd.init(load_case(case))

    def recovered(st):
        cyc, rest = cycles(line_order(st.x, st.xi, st.b, None))
        return sorted(len(c) for c in cyc), int(rest.sum())

    assert recovered(st) == ([100, 100], 0)
    events = []
    for _ in range(2):
        st = dd.step(model, st, 4.0)
        d = dd.diagnostics(model, st)
        events.append(d["annihilations"])
        assert d["burgers_content_drift"] <= 10 * content_roundoff(st.b, st.xi)
        assert d["closedness_residual_relative"] < 1e-12
        assert d["removed_content"] == 0.0
    assert events[0] == 0 < events[-1]  # they met at the second step, and reconnected
    m = st.x.shape[0]
    assert recovered(st) == ([m], 0)  # one closed line through every monopole
    # where they met (the origin; the cusps have retracted to |y| > 0.5 a) nothing is left:
    # no monopole, so none with |b (x) xi| above any threshold
    assert not np.any(np.linalg.norm(st.x[:, :2], axis=1) < 0.5)


def test_bcc_grain_on_the_line_free_scheme_keeps_its_invariants():
    """The seeds' BCC grain (three loops of one Burgers vector on three {110} planes, with
    cross-slip of the screw parts) on the line-free scheme: the stencils now take nodes of any
    loop of that Burgers vector (there are no loop labels), and still the Burgers content
    stays at round-off (gamma_n bound, one per step) and the weak closedness at round-off
    (measured: drift 1e-14, closedness 2e-16 over 10 steps; 1e-9 drift was the bug the
    line-based test guards against)."""
    model, st = dd.init(load_case("examples/bcc_grain.toml", ['transport.scheme="line-free"']))
    initial = content_roundoff(st.b, st.xi)
    for k in range(1, 11):
        st = dd.step(model, st, 4.0)
        d = dd.diagnostics(model, st)
        assert d["burgers_content_drift"] <= initial + (1 + k) * content_roundoff(st.b, st.xi)
        assert d["closedness_residual_relative"] < 1e-14
    assert d["cross_slips"] > 0 and d["nodes"] == d["monopoles"]
    cyc, rest = cycles(line_order(st.x, st.xi, st.b, None))
    assert sorted(len(c) for c in cyc) == [96, 96, 96] and not rest.any()  # three loops still


def test_rectangle_loop_is_closed_with_its_area():
    """``kind = "rectangle"``: a closed glide loop (sum xi = 0 to round-off) running
    counter-clockwise about its normal, slipped area length x width, long sides along
    ``direction`` (two straight dislocations of opposite sign)."""
    loops = [{"kind": "rectangle", "length": 12.0, "width": 3.0, "center": [1.0, 2.0, 0.0],
              "normal": [0.0, 0.0, 1.0], "direction": [0.0, 1.0, 0.0],
              "burgers": [0.0, 1.0, 0.0], "monopoles": 60}]
    model, st = dd.init(load_case(glide_case("line-free", loops=loops)))
    assert np.abs(st.xi.sum(axis=0)).max() < 1e-13
    area = 0.5 * np.cross(st.x, st.xi).sum(axis=0)
    np.testing.assert_allclose(area, [0.0, 0.0, 36.0], rtol=1e-13, atol=1e-12)
    long_sides = np.abs(st.x[:, 0] - 1.0) > 1.4
    np.testing.assert_allclose(np.abs(st.xi[long_sides, 1]), 12.0 / 24, rtol=1e-13)
    assert np.all(st.xi[long_sides, 1] * (st.x[long_sides, 0] - 1.0) > 0)  # opposite signs



def _max_kink(st) -> float:
    """The largest angle (degrees) between the line elements of neighbouring free monopoles of a
    slightly bowed source on its glide plane z = 0 (ordered along the segment, y): a smooth line
    of curvature k and spacing l turns by about l k between neighbours."""
    t = st.xi / np.linalg.norm(st.xi, axis=1)[:, None]
    f = np.flatnonzero(~st.pinned & (np.abs(st.x[:, 2]) < 1e-9))
    f = f[np.argsort(st.x[f, 1])]
    c = np.clip(np.einsum("ki,ki->k", t[f[:-1]], t[f[1:]]), -1.0, 1.0)
    return float(np.degrees(np.arccos(c)).max())


@pytest.mark.slow  # about 30 s on two shared cores (two runs of 60 steps)
def test_blended_values_stop_the_kink_at_the_support_radius_of_pins(monkeypatch):
    """A Frank-Read source (L = 30 a, 0.8 tau_HL, dt = 5) bowing slightly on the line-free
    scheme.  With the plain values switched to the corrected ones where the stencil rows stop
    reaching the pins (the former rule of monge.core.lines.stencil._one_map) a kink grows
    there, ~7 a from the pins, exponentially: 28 degrees between neighbours by step 60
    (measured).  With the partition-of-unity blend it stays below 10 degrees (measured 6.6;
    it grows on next to the pins to ~25 degrees by step 110, measured, not asserted here;
    the bowed arc itself turns by l k ~ 1.4 degrees between neighbours: the blend does not make
    the line fully smooth next to its pins, docs/dislocations.md "Line-free scheme").
    Invariants at round-off in both.  The remeshing's filters are off here (``resync`` =
    ``smooth`` = 0), so that only the stencil's rule differs: with their defaults (1) both
    rules keep the kink at 3.2-3.3 degrees (measured)."""
    import monge.core.lines.stencil as stc
    from monge.verification.dislocations import frank_read_activation_stress

    L = 30.0
    tau = 0.8 * frank_read_activation_stress(L, 1.0, 0.3, 1.0, 1.0, 0.1, 1.0)  # screw, mu=b=a=1
    case = {"problem": "dislocations", "material": dict(MAT),
            "loops": [{"kind": "frank-read", "length": L, "normal": [0, 0, 1.0],
                       "direction": [0, 1.0, 0], "burgers": [0, 1.0, 0], "monopoles": 40}],
            "loading": {"stress": [0, 0, 0, -tau, 0, 0]},
            "transport": {"scheme": "line-free", "max_step": 1.0, "resync": 0.0,
                          "smooth": 0.0},
            "time": {"end": 1e9, "dt": 1.0}, "output": {"vtk": False, "plot": False}}
    import monge.solvers.dislocations.transport as dtr

    monkeypatch.setattr(dtr, "PIN_MAP", "blend")  # the rules before the Dirichlet map
    kinks = {}
    for rule in ("blend", "switch"):
        monkeypatch.setattr(stc, "_BLEND", rule)
        model, st = dd.init(load_case(case))
        for _ in range(60):
            st = dd.step(model, st, 5.0)
            d = dd.diagnostics(model, st)
            assert d["burgers_content_drift"] < 1e-13 * d["line_length"]
            assert d["closedness_residual"] < 1e-13
        kinks[rule] = _max_kink(st)
    assert kinks["blend"] < 10.0, kinks
    assert kinks["switch"] > 2.0 * kinks["blend"], kinks


# ---------------------------------------------------------------------------------------------
# two straight dislocations of opposite sign on one glide plane (issue 18, "Annihilation")
# ---------------------------------------------------------------------------------------------
def dipole_force(d, length, mu=1.0, nu=0.3, a=1.0, b=1.0) -> float:
    """Glide force per length on the middle of one long side of a closed rectangle of screw
    sides (length L, along b) and edge sides (width d): the attraction of two straight screws
    of opposite sign on one glide plane, mu b^2 / (2 pi d), with its finite-size factor from
    the Peach-Koehler line integral (Hirth & Lothe, Theory of Dislocations, 2nd ed. 1982,
    eq. 4-37) over the other three sides, S = sqrt(L^2/4 + d^2):

        the other long side (screw):  (L/2) / S,
        the two short sides (edge):   2 d^2 / ((1 - nu) L S)

    (the side itself gives nothing: b and its tangent are parallel to the separation from any
    of its points), and the core factor of the non-singular kernel for a straight screw,
    d^2/rho_a^2 (1 + a^2/rho_a^2) = 1 - eps^2, eps = a^2/rho_a^2 (Cai et al. 2006; taken from
    monge.verification.dislocations.straight_screw_stress)."""
    s = math.sqrt(0.25 * length**2 + d * d)
    finite = (0.5 * length + 2.0 * d * d / ((1.0 - nu) * length)) / s
    # the non-singular stress of an infinite screw (along z, b = e_z) at distance d along x:
    # sigma_yz, whose glide force on a screw of opposite sign there is attractive, b sigma_yz
    sig = vd.straight_screw_stress(np.array([[d, 0.0, 0.0]]), b, mu, a)
    return finite * b * float(np.asarray(sig).reshape(-1, 3, 3)[0, 1, 2])


def _separation(st, window=2.0) -> float:
    """Distance between the two lines at the middle (|x| < window): the free monopoles of
    line element -x (the upper line) against those of +x."""
    f = ~st.pinned & (np.abs(st.x[:, 0]) < window)
    up, lo = f & (st.xi[:, 0] < 0), f & (st.xi[:, 0] > 0)
    return float(st.x[up, 1].mean() - st.x[lo, 1].mean())


def test_two_straight_dislocations_of_opposite_sign_attract_meet_and_annihilate():
    """examples/dipole_annihilation.toml: two straight screws of opposite sign (b = e_x, 5 a
    apart, L = 60 a) on one glide plane, pinned at their ends, no applied stress.

    * They attract at the speed of the analytic Peach-Koehler force: after a first step of
      dt = 0.25 the middle approaches at v = M F(d) each (the step is implicit: F at the new
      separation), F of :func:`dipole_force`, within (h/L)^2 = 1.7e-3, h = transport.support:
      the map of support h averages the force along the line (a Gaussian of variance
      h^2/(2 gamma), twice: onto the nodes, back onto the monopoles), and F varies along it on
      the scale L (measured 9.5e-4; 1.4e-4 at L = 100 a, 1.8e-3 at h = 4 a).  The time step
      (O((v dt/d)^2) = 4e-6), the minimiser (rtol 1e-6) and the midpoint rule of the pair sum
      (spacing d/7, spectrally accurate) are below that.  The straight-line value
      mu b^2 / (2 pi d) alone is 2.4 % lower here (finite length and short sides: 3.7 (d/L)^2)
      and 0.15 % higher (the core, (a/d)^4), which the test asserts too.
    * They meet at about the time two infinite straight lines take, t* = pi d0^2 /
      (2 M mu b^2) (d^2 = d0^2 - 2 M mu b^2 t / pi): t* lies within 5 % of the step in which
      they reconnect (the finite length speeds the approach by 2.4 %, the core slows its
      last stretch, below d ~ a, by ~1.5 %; measured: t* = 39.3 in the step (40.25, 42.25]).
    * They annihilate: the stretch between the pins reconnects into two small loops, one round
      each pinned end (two lines of the measure, each with the pins of one end), and nothing
      is left where the lines cancelled: no monopole at all within |x| < L/4, so none above
      any threshold of |b (x) xi| (measured: the cusps stand at |x| > 22 a by t = 44).
    * The Burgers content (gamma_n bound, one per step) and the weak closedness stay at
      round-off through the event, and no content is removed."""
    model, st = dd.init(load_case("examples/dipole_annihilation.toml"))
    L, d0 = 60.0, 5.0
    assert abs(_separation(st) - d0) < 1e-12
    initial = content_roundoff(st.b, st.xi)

    def invariants(st, k):
        d = dd.diagnostics(model, st)
        assert d["burgers_content_drift"] <= initial + (1 + k) * content_roundoff(st.b, st.xi)
        assert d["closedness_residual_relative"] < 1e-12
        assert d["removed_content"] == 0.0
        return d

    h = 0.25
    st = dd.step(model, st, h)
    invariants(st, 1)
    d1 = _separation(st)
    v = 0.5 * (d0 - d1) / h
    f = dipole_force(d1, L)
    tol = (model.case.transport.support / L) ** 2
    assert abs(v / f - 1.0) < tol, (v, f)  # M = 1/B = 1
    eps = 1.0 / (d1 * d1 + 1.0)
    straight = 1.0 / (2 * math.pi * d1)
    assert abs(v / straight - 1.0) < 3.71 * (d1 / L) ** 2 + eps * eps + tol

    t_meet, k, dt = None, 1, 2.0
    while st.t < 44.0 - 1e-9:
        before = dd.diagnostics(model, st)["annihilations"]
        st = dd.step(model, st, dt)
        k += 1
        d = invariants(st, k)
        if t_meet is None and d["annihilations"] > before:
            t_meet = st.t
    t_star = math.pi * d0**2 / 2
    assert t_meet is not None, "they never met"
    assert t_meet - dt - 0.05 * t_star < t_star < t_meet + 0.05 * t_star, (t_meet, t_star)
    lab = ms.clusters(st.x, st.b, 1.5)
    assert np.unique(lab).size == 2
    for c in np.unique(lab):  # each line holds the pins of one end only
        side = np.sign(st.x[(lab == c) & st.pinned, 0])
        assert side.size and np.all(side == side[0])
    assert not np.any(np.abs(st.x[:, 0]) < L / 4)


def test_rectangle_with_pinned_ends_is_a_pinned_dipole():
    """``pinned_ends = true``: the short sides and the last width/2 of each long side are
    pinned, the rest of the long sides (two straight segments of opposite sign) is free; a
    value that is not a boolean is a CaseError naming the key."""
    loops = [{"kind": "rectangle", "length": 20.0, "width": 4.0, "normal": [0.0, 0.0, 1.0],
              "direction": [1.0, 0.0, 0.0], "burgers": [1.0, 0.0, 0.0], "monopoles": 96,
              "pinned_ends": True}]
    _, st = dd.init(load_case(glide_case("line-free", loops=loops)))
    free = ~st.pinned
    assert np.all(np.abs(st.x[free, 0]) < 10.0 - 2.0)
    assert np.all(np.abs(np.abs(st.x[free, 1]) - 2.0) < 1e-12)  # on the long sides only
    assert np.all(st.pinned[np.abs(st.x[:, 0]) > 8.0])
    loops[0]["pinned_ends"] = "yes"
    with pytest.raises(CaseError) as err:
        load_case(glide_case("line-free", loops=loops))
    assert err.value.key == "loops.0.pinned_ends"


def test_the_line_free_map_is_held_at_zero_at_the_pins():
    """``line_stencil(pin_radius=R)`` (the line-free scheme's map next to pins): the
    displacement field is g(r) sum_free u_c N~_c, g = z (2 - z), z = min(r/R, 1), r the distance
    to the nearest pin, so a uniform motion u of every free node moves monopole a by exactly
    g(r_a) u (the free values N~ reproduce constants), which is 0 at a pin and grows linearly
    from it; the rows still sum to one with the pins, their W rows to zero, and the
    push-forward conserves the content to round-off."""
    from monge.core.lines import line_stencil, push_forward

    x, b, xi = straight_chain([0, 0, 0], [1, 0, 0], 12.0, [0, 1.0, 0], 40)
    x = x - [6.0, 0, 0]
    pin = np.abs(x[:, 0]) > 5.8  # one monopole at each end
    R = 2.5
    st = line_stencil(x, b, xi, fixed=pin, shape="gaussian", h=2.5, pin_radius=R)
    N = st.N.toarray()
    free_cols = ~pin[st.nodes]
    r = np.min(np.linalg.norm(x[:, None, :] - x[pin][None, :, :], axis=2), axis=1)
    z = np.minimum(r / R, 1.0)
    g = z * (2 - z)
    np.testing.assert_allclose(N[~pin][:, free_cols].sum(axis=1), g[~pin], rtol=0, atol=1e-12)
    np.testing.assert_allclose(N[~pin].sum(axis=1), 1.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(st.W.toarray()[~pin].sum(axis=1), 0.0, atol=1e-12)
    u = np.where(free_cols[:, None], [0.0, 0.0, 0.3], 0.0)
    x1, xi1 = push_forward(st, x, xi, u)
    np.testing.assert_allclose(x1[:, 2], 0.3 * np.where(pin, 0.0, g), rtol=0, atol=1e-12)
    np.testing.assert_allclose(b.T @ xi1, b.T @ xi, rtol=0, atol=4 * content_roundoff(b, xi))


def test_turning_pins_follow_the_one_sided_derivative_of_the_map():
    """``line_stencil(pin_radius=R, turning=pins)``: a pin fixes a point, not a direction.
    Its line element is pushed forward by the derivative of the map held at zero at the pins,
    taken along its tangent towards the free line it ends: phi = x + g(r) u~ with g = z (2 - z)
    and u~ = u for a uniform motion u of the free nodes (the corrected values reproduce
    constants), so xi_p' = xi_p + sigma |xi_p| (2 / R) u, sigma = +1 at the start of the line
    (the free line ahead of the pin's tangent) and -1 at its end; the pin itself does not
    move, and the content is conserved to round-off (the free columns sum to zero with the
    pins' rows in them)."""
    from monge.core.lines import line_stencil, push_forward

    x, b, xi = straight_chain([0, 0, 0], [1, 0, 0], 12.0, [0, 1.0, 0], 40)  # x in (-6, 6)
    pin = np.abs(x[:, 0]) > 5.8  # one monopole at each end
    assert int(pin.sum()) == 2
    R = 2.5
    st = line_stencil(x, b, xi, fixed=pin, shape="gaussian", h=2.5, pin_radius=R, turning=pin)
    u = np.where(~pin[st.nodes][:, None], [0.0, 0.0, 0.3], 0.0)
    x1, xi1 = push_forward(st, x, xi, u)
    np.testing.assert_array_equal(x1[pin], x[pin])
    sigma = -np.sign(x[pin, 0])  # the free line lies towards x = 0 from each pin
    length = np.linalg.norm(xi[pin], axis=1)
    expect = xi[pin] + (sigma * length * 2.0 / R)[:, None] * [0.0, 0.0, 0.3]
    np.testing.assert_allclose(xi1[pin], expect, rtol=0, atol=1e-12)
    np.testing.assert_allclose(b.T @ xi1, b.T @ xi, rtol=0, atol=4 * content_roundoff(b, xi))
    # without turning the pins keep their line elements
    st0 = line_stencil(x, b, xi, fixed=pin, shape="gaussian", h=2.5, pin_radius=R)
    np.testing.assert_array_equal(push_forward(st0, x, xi, u)[1][pin], xi[pin])


@pytest.mark.slow  # about 15 s on two shared cores (30 steps)
def test_line_free_frank_read_source_bows_past_the_semicircle_with_the_map_held_at_its_pins():
    """The source of L = 40 a at 1.4 tau_HL on the line-free scheme, dt = min(60, 0.8 a /
    v_max).  With the blend next to the pins it tore at h = 0.28 L (a gap next to a pin) and
    its swept area lagged (0.49 pi L^2/8 at h = 0.34 L); with the map held at zero at the pins
    (monge.core.lines.stencil._dirichlet_map) it bows past the semicircle as one line
    (h > L/2 within 30 steps, one cluster of the measure), its swept area at least that of
    the circular segment of the same sagitta (the line is flatter at its top: screw and edge
    line tensions differ; measured 1.18 pi L^2/8 at h = 0.51 L against 1.01 for the arc), and
    the largest angle between neighbouring free line elements stays below 20 degrees
    (measured 11.6, 2 a from the pins; the arc turns by l k ~ 2 degrees).  Invariants at
    round-off.  What it does not do yet: emit a loop (docs/dislocations.md "Pinned lines")."""
    from scipy.spatial import cKDTree

    L = 40.0
    tau = 1.4 * vd.frank_read_activation_stress(L, 1.0, 0.3, 1.0, 1.0, 0.1, 1.0)
    case = {"problem": "dislocations", "material": dict(MAT),
            "loops": [{"kind": "frank-read", "length": L, "normal": [0, 0, 1.0],
                       "direction": [0, 1.0, 0], "burgers": [0, 1.0, 0],
                       "monopoles": int(L / 0.75)}],
            "loading": {"stress": [0, 0, 0, -tau, 0, 0]},
            "transport": {"scheme": "line-free", "max_step": 1.0},
            "time": {"end": 1e9, "dt": 1.0}, "output": {"vtk": False, "plot": False}}
    model, st = dd.init(load_case(case))
    vmax, h = tau, 0.0
    for _ in range(30):
        st = dd.step(model, st, min(60.0, 0.8 / vmax))
        free = ~st.pinned
        vmax = float(np.max(np.linalg.norm(st.velocity[free], axis=1)))
        d = dd.diagnostics(model, st)
        assert d["burgers_content_drift"] < 1e-13 * d["line_length"]
        assert d["closedness_residual"] < 1e-13
        f = np.flatnonzero(free & (np.abs(st.x[:, 2]) < 1e-9))
        t = st.xi[f] / np.linalg.norm(st.xi[f], axis=1)[:, None]
        _, nb = cKDTree(st.x[f]).query(st.x[f], k=3)
        cos = np.einsum("ki,kji->kj", t, t[nb[:, 1:]])
        assert float(np.degrees(np.arccos(np.clip(cos.min(), -1, 1)))) < 20.0
        h = float(st.x[free, 0].max())
        if h > 0.5 * L:
            break
    assert h > 0.5 * L and lines(st) == 1
    area = abs(0.5 * float(np.cross(st.x[free], st.xi[free]).sum(axis=0)[2]))
    rad = (L * L / 4 + h * h) / (2 * h)  # the arc through the pins with sagitta h
    half = math.pi - math.asin(L / (2 * rad))  # past the semicircle: the larger segment
    assert area > rad * rad * (half - math.sin(half) * math.cos(half))


def test_close_lines_closes_two_lines_open_by_opposite_amounts_and_keeps_the_content():
    """core.lines.remesh.close_lines after a reconnection: two loops of one Burgers vector
    open by opposite amounts (the bridges' chords against the lines' elements) are each closed
    to round-off, the content kept to round-off; a pinned monopole, a monopole in no line and
    a closed loop of another Burgers vector are not changed, and the change is the least one
    in the length-weighted metric (proportional to each monopole's length)."""
    from monge.core.lines.remesh import close_lines

    x1, b1, xi1 = circular_loop([0, 0, 0], [0, 0, 1], 10.0, [1.0, 0, 0], 60)
    x2, b2, xi2 = circular_loop([30, 0, 0], [0, 0, 1], 5.0, [1.0, 0, 0], 30)
    x3, b3, xi3 = circular_loop([0, 30, 0], [0, 0, 1], 5.0, [0.0, 1.0, 0], 30)
    gap = np.array([0.3, -0.2, 0.0])
    xi1, xi2 = xi1.copy(), xi2.copy()
    xi1[7] += gap  # the loop is open by +gap, the other by -gap: the sum is still closed
    xi2[3] -= gap
    loose = (np.array([[50.0, 0, 0]]), np.array([[1.0, 0, 0]]), np.array([[0.0, 0.4, 0]]))
    x = np.vstack([x1, x2, x3, loose[0]])
    b = np.vstack([b1, b2, b3, loose[1]])
    xi = np.vstack([xi1, xi2, xi3, loose[2]])
    lab = np.concatenate([np.zeros(60, np.int64), np.ones(30, np.int64),
                          np.full(30, 2, np.int64), [-1]])
    held = np.zeros(x.shape[0], bool)
    held[5] = True
    new, widest = close_lines(xi, b, lab, held)
    tol = 8 * content_roundoff(b, xi)
    np.testing.assert_allclose(widest, np.linalg.norm(gap), rtol=1e-12)
    np.testing.assert_allclose(b.T @ new, b.T @ xi, rtol=0, atol=tol)
    for k in range(3):
        assert np.linalg.norm(new[lab == k].sum(axis=0)) < tol
    assert new[5].tolist() == xi[5].tolist() and new[120].tolist() == xi[120].tolist()
    np.testing.assert_array_equal(new[90:120], xi[90:120])
    # the least change: dxi_a = -c |xi_a| / L over the free monopoles of the line
    free = np.flatnonzero((lab == 0) & ~held)
    length = np.linalg.norm(xi[free], axis=1)
    np.testing.assert_allclose(new[free] - xi[free],
                               -np.outer(length / length.sum(), gap), rtol=0, atol=tol)


def test_close_lines_leaves_a_piece_out_of_order_as_it_is():
    """A three-monopole cycle open by much of its length is a piece out of order at a cusp,
    not a line with a discretisation error: close_lines leaves it, and so the loop that holds
    its balance (alone, it cannot be closed without changing the content) is left too."""
    from monge.core.lines.remesh import MAX_CLOSING, close_lines

    x, b, xi = circular_loop([0, 0, 0], [0, 0, 1], 10.0, [1.0, 0, 0], 60)
    xi = xi.copy()
    piece = np.array([[0.3, 0.0, 0.0], [0.0, 0.3, 0.0], [-0.1, -0.1, 0.0]])
    assert np.linalg.norm(piece.sum(axis=0)) > MAX_CLOSING * np.linalg.norm(piece, axis=1).sum()
    xi[0] -= piece.sum(axis=0)  # the loop holds the piece's balance
    xi = np.vstack([xi, piece])
    b = np.vstack([b, np.tile(b[0], (3, 1))])
    lab = np.concatenate([np.zeros(60, np.int64), np.ones(3, np.int64)])
    new, _ = close_lines(xi, b, lab, np.zeros(63, bool), rtol=1e-10)
    np.testing.assert_array_equal(new, xi)
