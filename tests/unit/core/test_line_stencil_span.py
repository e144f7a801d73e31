"""A row of a line stencil must see its line element in the span of its offsets
(core/lines/stencil.py, ``_pattern`` and ``_unspanned``; docs/dislocations.md, "BCC grain").

Summing the rows' first moments weighted by b_a gives sum_a b_a (x) P_a xi_a = sum_c R_c (x) x_c,
which the closed columns make zero, P_a the projection onto the span of row a's offsets; only
sum_a b_a (x) xi_a = 0 holds, so a row whose cone holds a single node across its tangent makes
the closure's conditions inconsistent.  That happened in the BCC junction grain
(examples/bcc_grain_line_free_junction.toml) at t = 124: ``tests/data/bcc_junction_t124.npz``
holds that configuration (596 monopoles, three Burgers vectors of one junction group)."""

from pathlib import Path

import numpy as np
import pytest

from monge.case import load_case
from monge.core.lines import stencil as ls
from monge.errors import NumericalError
from monge.solvers import dislocations
from monge.solvers.dislocations.transport import transport_stencil

ROOT = Path(__file__).resolve().parents[3]


def _gamma(n: int) -> float:
    u = np.finfo(float).eps / 2
    return n * u / (1 - n * u)


def test_a_row_whose_cone_holds_one_node_across_its_tangent_takes_wider_cones():
    # the row at the origin, tangent x; one node in its 60-degree cone, 41 degrees off the
    # tangent line (as at the junction), and two 65 degrees off it, in and out of the plane
    t0 = np.array([1.0, 0.0, 0.0])
    u = [(-np.cos(np.radians(41)), -np.sin(np.radians(41)), 0.0),
         (np.cos(np.radians(65)), -np.sin(np.radians(65)), 0.0),
         (np.cos(np.radians(65)), 0.0, np.sin(np.radians(65)))]
    x = np.vstack([np.zeros(3), 0.3 * np.array(u[0]), 1.0 * np.array(u[1]), 1.2 * np.array(u[2])])
    t = np.tile(t0, (4, 1))
    cls = np.zeros(4, np.int64)
    h = np.full(4, 1.0)
    indptr, rows, cols, d, s = ls._pattern(x, t, cls, np.arange(4), h, 1.8, 1e-6)
    row0 = set(cols[rows == 0].tolist())
    assert row0 == {0, 1, 2, 3}
    assert not ls._unspanned(rows, d, t, 4)[0]
    # with the 60-degree cone alone the row had the close node only: its offsets span one
    # direction, and its tangent lies 66 % outside it
    keep = (np.abs(s) >= ls._CONE * np.linalg.norm(d, axis=1)) | (cols == rows)
    one = keep & (rows == 0)
    assert set(cols[one].tolist()) == {0, 1}
    assert ls._unspanned(rows[one], d[one], t, 4)[0]


def test_the_junction_grain_at_t_124_closes_at_round_off():
    data = np.load(ROOT / "tests" / "data" / "bcc_junction_t124.npz")
    model, _ = dislocations.init(load_case(ROOT / "examples" / "bcc_grain_line_free_junction.toml"))
    st = transport_stencil(model, data["x"], data["b"], data["xi"], data["node"], data["pinned"],
                           data["line"])
    b = data["b"]
    m = b.shape[0]
    R = np.asarray(st.W.T @ b)
    scale = float(np.linalg.norm(b, axis=1).max()) * float(np.abs(st.W).max())
    # the columns close to round-off (the relative closedness bound of the long grain test,
    # gamma_M); before, 1e-13 with a stencil defect of 0.05
    assert np.abs(R).max() <= _gamma(m) * scale
    # and the rows' conditions are met as at every other step of the grain (1e-7 to 1.7e-6
    # measured; 0.05 before)
    assert st.defect < 1e-4


def test_the_gaussian_fall_back_takes_only_the_rows_where_the_line_lme_does_not_exist():
    # a closed loop, nodes on every other monopole; one monopole's line element turned 85
    # degrees in the plane: every node of its support lies on one side of its tangent line,
    # so its line LME does not exist.  Only its row falls back on the Gaussian; before, every
    # row did, and a cusp next to a Frank-Read source put a loop 100 a away on the Gaussian
    # map step after step, which rippled and tore it (docs/dislocations.md "Repeated
    # emission")
    from monge.core.lines import circular_loop, line_stencil

    x, b, xi = circular_loop([0, 0, 0], [0, 0, 1.0], 4.0, [1.0, 0, 0], 24)
    nodes = np.arange(0, 24, 2)
    ref = line_stencil(x, b, xi, nodes=nodes, shape="lme", closure=True)
    k, a = 5, np.radians(85.0)
    turned = xi.copy()
    turned[k] = np.cos(a) * xi[k] + np.sin(a) * np.cross([0, 0, 1.0], xi[k])
    st = line_stencil(x, b, turned, nodes=nodes, shape="lme", closure=True)
    assert ref.shape == "lme" and st.shape == "lme+gaussian"
    diff = np.abs((st.N - ref.N).toarray()).max(axis=1)
    assert np.flatnonzero(diff > 0).tolist() == [k]
    # the row that fell back is the Gaussian's, still a partition of unity, and the closure
    # holds to round-off (the defect of the corrected stencil)
    assert abs(st.N[k].sum() - 1.0) < 1e-14
    assert st.defect < 1e-12
    # without the closure there is no fall-back: the line LME's failure is an error
    with pytest.raises(NumericalError, match="monopole 5"):
        line_stencil(x, b, turned, nodes=nodes, shape="lme", closure=False)


def test_a_row_that_its_nodes_cannot_make_consistent_is_named_and_made_a_node():
    # examples/frank_read_emission.toml at t = 9 476 (session 18's trajectory): the first
    # free monopole past a pin of the re-formed source (141, at (-0.3, 10.1)) has its element
    # across the line through the positions, and in its cone only the two pins and two nodes
    # 9 a away.  The least-change closure of the source then went nearly singular: terms
    # |W_ac| |x_c - x_a| / |xi_a| of 1.6e6 (at most 13 on the example's other states), and the
    # map reversed line elements at every step size (the run stopped after 16 cuts).  With
    # that monopole a node of its own the stencil is sane again (what retransport does).
    from monge.core.lines import wildest_row

    data = np.load(ROOT / "tests" / "data" / "frank_read_wild_row.npz")
    model, _ = dislocations.init(load_case(ROOT / "examples" / "frank_read_emission.toml"))
    args = (data["x"], data["b"], data["xi"])
    st = transport_stencil(model, *args, data["node"], data["pinned"], data["line"])
    assert wildest_row(st, data["x"], data["xi"]) == 141
    node = data["node"].copy()
    node[141] = True
    st = transport_stencil(model, *args, node, data["pinned"], data["line"])
    assert wildest_row(st, data["x"], data["xi"]) is None
    assert np.abs(st.W.data).max() < 10.0 and st.defect < 1e-8
