"""Junctions on the line-free scheme: two glide loops of a BCC crystal driven together on
intersecting {110} planes meet along the planes' intersection, and zip into a [100] junction by
Frank's rule (monge.solvers.dislocations.measure.zip_junctions), or not.

After a junction the lines of one Burgers vector end on it, so the column closure per Burgers
vector (which needs sum xi = 0 per Burgers vector) cannot hold; the transport closes the columns
of a junction group on the conserved current itself, sum_a b_a W_ac = 0
(monge.core.lines.closure.junction_column_blocks).  Independent references: the worst-case
round-off of the content sum (Higham §4.2) and of the closedness sums, Frank's b^2 rule (Frank,
Physica 15 (1949) 131; Hirth & Lothe §10-2), and the energy of the configuration before and
after the event (no number from the solver's own output).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

import monge.solvers.dislocations as dd
from monge.case import load_case
from monge.core.lines.closure import junction_groups
from monge.solvers.dislocations import measure as ms
from monge.solvers.dislocations.energies import configuration_energy
from monge.solvers.dislocations.step import increment, remesh_lines
from monge.verification.dislocations import content_roundoff
from monge.verification.dislocations import gamma_n as gamma

S2, S3 = math.sqrt(2.0), math.sqrt(3.0)
B1 = np.array([1.0, 1, 1]) / S3  # 1/2[111] with a0 = 2/sqrt(3) (|b| = 1)


def closedness_roundoff(st) -> float:
    """gamma_k max_c sum_a |b_a| |W_ac| / max |b|, k the most entries of a column: the
    worst-case round-off of the column sums R_c = sum_a b_a W_ac (relative to |b|)."""
    W = abs(st.stencil.W).tocsc()
    k = int(np.diff(W.indptr).max())
    per = np.asarray(W.T @ np.linalg.norm(st.b, axis=1)).max()
    return gamma(k) * float(per) / float(np.linalg.norm(st.b, axis=1).max())


def two_loops(b2, stress, R=6.0, gap=1.0, n=48):
    """Glide loops of 1/2[111] on (10-1) and of b2 on (101), R + gap from the y axis along
    which the planes intersect: expanding under the stress, they meet on that axis with about
    parallel tangents (|t1 . t2| = 1 where they first touch)."""
    loops = [{"kind": "glide", "radius": R, "center": ((R + gap) / S2 * np.array([1.0, 0, 1])
                                                       ).tolist(),
              "normal": (np.array([1.0, 0, -1]) / S2).tolist(), "burgers": B1.tolist(),
              "monopoles": n},
             {"kind": "glide", "radius": R, "center": ((R + gap) / S2 * np.array([1.0, 0, -1])
                                                       ).tolist(),
              "normal": (np.array([1.0, 0, 1]) / S2).tolist(), "burgers": list(b2),
              "monopoles": n}]
    case = {"problem": "dislocations", "name": "junction",
            "material": {"shear_modulus": 1.0, "poisson_ratio": 0.3, "core_radius": 1.0,
                         "drag": 1.0},
            "loops": loops, "loading": {"stress": stress}, "crystal": {"slip_systems": "bcc-110"},
            "transport": {"scheme": "line-free"}, "time": {"end": 1.0, "dt": 2.0},
            "output": {"vtk": False, "plot": False}}
    return dd.init(load_case(case))


def energy(model, st) -> float:
    e, ec, _ = configuration_energy(model, st.x, st.b, st.xi)
    return e + ec


def test_a_100_junction_forms_by_franks_rule_with_the_invariants_at_round_off():
    """1/2[111] on (10-1) and 1/2[1-1-1] on (101) (entered as 1/2[-111], so that the lines
    meet with one sense: b1 + b2 = [100], |b3|^2 = 1 against 3/4 + 3/4) under sigma_12 = -0.3
    (resolved shear 0.12 on both systems, above the loops' critical stress): the lines meet
    on [010] and zip into a [100] junction, which then lengthens (measured: first junction
    monopole at t = 8, 15 by t = 40, a [100] segment 8.4 a long, 7 a from end to end).

    Through the event and after it the Burgers content stays at the round-off of its sum
    (gamma_n sum |b||xi| per step) and the weak closedness at the round-off of the column sums,
    nothing is removed with content; the elastic + core energy falls at the zip (the same
    configuration before and after the remeshing that forms it); and the [100] monopoles
    are one group with the arms they join (one map, closed on sum b W)."""
    model, st = two_loops((-np.array([1.0, -1, -1]) / S3).tolist(), [0, 0, 0, 0, 0, -0.3])
    initial = content_roundoff(st.b, st.xi)
    b3 = np.array([2.0 / S3, 0, 0])
    formed_at, k = None, 0
    while k < 20:
        prev = st
        st = dd.step(model, st, 2.0)
        k += 1
        d = dd.diagnostics(model, st)
        assert d["burgers_content_drift"] <= initial + (1 + k) * content_roundoff(st.b, st.xi)
        assert d["closedness_residual_relative"] <= closedness_roundoff(st)
        assert d["removed_content"] == 0.0
        if formed_at is None and d["junctions"] > 0:
            formed_at = k
            # the event itself: the increment of that step, then its remeshing (the zip)
            inc = increment(model, prev, 2.0)
            moved = replace(prev, x=inc.x, xi=inc.xi, normals=inc.normals)
            zipped = remesh_lines(model, moved)
            assert zipped.totals.junctions > prev.totals.junctions
            np.testing.assert_array_equal(zipped.x, st.x)  # the event the step went through
            assert energy(model, zipped) < energy(model, moved)
        if formed_at is not None and k >= formed_at + 6:
            break
    assert formed_at is not None and formed_at < 10
    junction = np.all(np.abs(st.b - b3) < 1e-12, axis=1)
    assert junction.sum() >= 2
    g = junction_groups(st.b)
    assert np.unique(g).size == 1  # 1/2[111], 1/2[1-1-1] and [100]: one junction group
    # the junction lies along the planes' intersection [010]
    t3 = st.xi[junction].sum(axis=0)
    assert abs(t3[1]) / np.linalg.norm(t3) > 0.95


def test_the_unfavourable_pair_meets_and_does_not_form_a_110_junction():
    """1/2[111] on (10-1) and 1/2[11-1] on (101) (entered as 1/2[-1-11]) under sigma_23 = 0.3:
    the lines meet on [010] with one sense (t1 . t2 = 1), where b1 + b2 = [110] would raise
    the line energy (|b3|^2 = 2 against 3/2): they come within the capture radius (measured:
    0.007 a) and no junction forms; the invariants stay at round-off."""
    model, st = two_loops((-np.array([1.0, 1, -1]) / S3).tolist(), [0, 0, 0, 0.3, 0, 0])
    assert not bool(ms.frank_favourable(B1[None], (np.array([1.0, 1, -1]) / S3)[None])[0])
    initial = content_roundoff(st.b, st.xi)
    closest = np.inf
    for k in range(1, 15):
        st = dd.step(model, st, 2.0)
        d = dd.diagnostics(model, st)
        assert d["junctions"] == 0
        assert d["burgers_content_drift"] <= initial + (1 + k) * content_roundoff(st.b, st.xi)
        assert d["closedness_residual_relative"] <= closedness_roundoff(st)
        first = np.all(st.b == st.b[0], axis=1)
        gap = np.linalg.norm(st.x[first][:, None] - st.x[~first][None], axis=2).min()
        closest = min(closest, gap)
    assert closest < model.case.transport.capture_radius
    assert np.unique(st.b, axis=0).shape[0] == 2


def test_junction_groups_join_the_burgers_vectors_of_a_junction_only():
    """Frank's node rule b3 = +-b1 +-b2 joins multiplicities; without the sum present, or for
    Burgers vectors that sum to none present, every multiplicity is its own group."""
    b2 = np.array([1.0, -1, -1]) / S3
    b3 = B1 + b2
    g = junction_groups(np.array([B1, b2, b3, [0, 0, 1.0]]))
    assert g[0] == g[1] == g[2] != g[3]
    g = junction_groups(np.array([B1, b2, [0, 0, 1.0]]))
    assert np.unique(g).size == 3


def segment(p, q, b, n):
    from monge.core.lines import straight_chain

    p, q = np.asarray(p, float), np.asarray(q, float)
    return straight_chain(0.5 * (p + q), q - p, float(np.linalg.norm(q - p)), b, n)


@pytest.mark.parametrize("sense", [1.0, -1.0])
def test_the_junction_closure_keeps_the_content_of_a_network_exact(sense):
    """A theta-shaped network: the junction b3 = b1 + b2 from P to Q, and b1 and b2 each
    from Q back to P round a rectangle in its own plane (Frank's node rule at P and Q).  Its
    tensor content vanishes although sum xi != 0 per Burgers vector, and a random displacement
    of the one map on its monopoles keeps the content (to the round-off of its sum) and the
    closedness R_c = sum_a b_a W_ac = 0 (to the round-off of the column sums), where the
    closure per Burgers vector cannot (measured: R ~ 0.3 without the groups).  ``sense`` flips
    the junction's line element and Burgers vector together (b (x) xi unchanged; the
    canonical sign then differs)."""
    from monge.core.lines import line_stencil, push_forward

    b2 = np.array([1.0, -1, -1]) / S3
    b3 = B1 + b2
    P, Q = np.array([0, -2.0, 0]), np.array([0, 2.0, 0])
    parts = [segment(P, Q, b3, 8)]
    for b, arm in ((B1, np.array([1.0, 0, 1]) / S2), (b2, np.array([1.0, 0, -1]) / S2)):
        corners = [Q, Q + 3 * arm, P + 3 * arm, P]
        for p, q, n in zip(corners[:-1], corners[1:], (6, 8, 6), strict=True):
            parts.append(segment(p, q, b, n))
    x = np.vstack([p[0] for p in parts])
    b = np.vstack([p[1] for p in parts])
    xi = np.vstack([p[2] for p in parts])
    xi[:8] *= sense
    b[:8] *= sense
    b, xi = ms.canonical(b, xi)
    content = b.T @ xi
    assert np.abs(content).max() < 1e-13  # a closed network
    assert np.linalg.norm(xi[8:28].sum(axis=0)) > 3.9  # b1's lines alone are open
    kw = {"shape": "gaussian", "h": 1.25, "pin_blend": True}
    rng = np.random.default_rng(3)
    u = 0.05 * rng.standard_normal((x.shape[0], 3))
    per_class = line_stencil(x, b, xi, **kw)
    assert np.abs(np.asarray(per_class.W.T @ b)).max() > 1e-3  # not closed per class
    st = line_stencil(x, b, xi, groups=junction_groups(b), **kw)
    _, xi1 = push_forward(st, x, xi, u)
    np.testing.assert_allclose(b.T @ xi1, content, rtol=0,
                               atol=2 * content_roundoff(b, xi) + 2 * content_roundoff(b, xi1))
    R = np.asarray(st.W.T @ b)
    W = abs(st.W).tocsc()
    bound = gamma(int(np.diff(W.indptr).max())) * float(
        np.asarray(W.T @ np.linalg.norm(b, axis=1)).max())
    assert np.abs(R).max() <= bound
    # and the map is still exact for an affine motion (a rotation about z, 0.01 rad)
    A = np.array([[0.0, -0.01, 0], [0.01, 0, 0], [0, 0, 0]])
    _, xi2 = push_forward(st, x, xi, x @ A.T)
    np.testing.assert_allclose(xi2, xi + xi @ A.T, rtol=0, atol=1e-10)


@pytest.mark.long
@pytest.mark.parametrize("name, event", [("bcc_grain_line_free_collide", "annihilations"),
                                         ("bcc_grain_line_free_junction", "junctions")])
def test_bcc_grain_topology_changes_keep_the_invariants_at_round_off(name, event, tmp_path):
    """The BCC grain with its loops 1 a apart (examples/bcc_grain_line_free_collide.toml:
    two loops of one Burgers vector meet, annihilate and reconnect; ..._junction.toml: the
    third loop of another 1/2<111> zips with the first into a [001] junction).  At every
    snapshot through the events: the content drift within the worst-case round-off of the
    content sums (gamma_n |b| L initially and per step), the relative closedness within
    gamma_M (a column sum has at most M terms, each below |b| in units of max |b|), nothing
    removed.  Measured (AMD EPYC, one core): 19 s and 203 s (to t = 200, shared core); drift
    <= 1.2e-14 and 2.0e-14, closedness <= 9e-16 and 1.1e-15; 9 annihilating pairs, 12 junction
    monopoles."""
    from monge.driver import run

    s = run(f"examples/{name}.toml", out=tmp_path)
    assert s["status"] == "completed"
    hist = [*s["history"], s["final"]]

    def roundoff(d):
        n, b = d["monopoles"], max(np.linalg.norm(v) for v in d["burgers_vectors"])
        return gamma(n) * b * d["line_length"]

    bound = roundoff(hist[0]) + (1 + s["steps"]) * max(roundoff(d) for d in hist)
    for d in hist:
        assert d["burgers_content_drift"] <= bound
        assert d["closedness_residual_relative"] <= gamma(d["monopoles"])
        assert d["removed_content"] == 0.0
    assert s["final"][event] > 0
    assert (tmp_path / f"{name}.png").is_file()
