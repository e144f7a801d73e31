r"""The line stencil: the transport map restricted to a line, and the push-forward through it.

A step moves the *nodes* c of the map (a subset of the monopoles: nodes carry the motion, the
monopoles the state, docs/theory.md §2.1) by u_c, and the map

    phi(x) = x + sum_c u_c N_c(x)

pushes the current forward (docs/theory.md §1.5, eq. 6.2 of §6.2): x_a <- phi(x_a),
xi_a <- grad phi(x_a) xi_a, b_a unchanged.  Both updates are linear in u, through the operators
of a *line stencil* (docs/theory.md §6.4, eq. 6.4)::

    x_a' = x_a + sum_c N_ac u_c,      xi_a' = xi_a + sum_c W_ac u_c,
    N_ac = N_c(x_a),                  W_ac = xi_a . grad N_c(x_a).

Why a line stencil.  A point of a curve is an extreme point of the convex hull of its
neighbours in 3D, where local max-ent (LME) shape functions do not exist (docs/theory.md §2.3:
the Newton problem for lambda has no minimiser).  Along the line they do: for monopole a, the
nodes c in its support are projected on its tangent t_a, s_c = t_a.(x_c - x_a), and the
one-dimensional LME shape functions of the nodes {s_c} at s = 0 give N_ac and dN_c/ds, so that
W_ac = |xi_a| dN_c/ds.  They come from the core, :func:`monge.core.shape.shape_functions`, in one
call: every monopole is a point at s = 0 whose candidate nodes are its own projected
neighbours.  The alternative ``shape = "gaussian"`` is the seeds' (and Deffo et al.'s) max-ent
Gaussian N_c(x) = exp(-beta_c |x - x_c|^2)/Z (beta_c = gamma/h_c^2, docs/theory.md §2.7),
defined everywhere; W_ac is its derivative along t_a.  It is also the fall-back where the line
LME does not exist (a monopole with nodes on one side only, as in a collapsing loop).  Nodes
enter a stencil if they have the same multiplicity (and line label), lie within the support
radius h_c sqrt(-ln tol/gamma), within 60 degrees of the tangent line, and carry a line element
of about the same sense (t_a . t_c > -0.3), so that the other side of a small loop does not
enter.

Neither stencil is exact by itself on curved, unevenly spaced lines; with ``closure`` (the
default) the values and the derivative weights are corrected to be exact for affine maps and
weakly closed (:mod:`monge.core.lines.closure`), so that the push-forward conserves the content
sum_a b_a (x) xi_a to round-off and keeps closed lines closed (docs/theory.md §1.6).

The push-forward itself is the core's: the stencil is returned as a
:class:`~monge.core.shape.ShapeFunctions` whose gradients are t_a W_ac/|xi_a| (the tangential
gradient, exact on the tangent, which is all the push-forward of a line element uses), and
:func:`push_forward` calls :func:`monge.core.transport.map_points`,
:func:`monge.core.transport.deformation_gradient` and :func:`monge.core.transport.push_line`.

Example
-------
>>> import numpy as np
>>> from monge.core.lines.curves import circular_loop
>>> x, b, xi = circular_loop([0, 0, 0], [0, 0, 1], 5.0, [1.0, 0, 0], 48)
>>> st = line_stencil(x, b, xi)
>>> x1, xi1 = push_forward(st, x, xi, 0.1 * x)          # dilation by 1.1
>>> bool(np.allclose(xi1, 1.1 * xi, rtol=0, atol=1e-13))
True
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from monge.core.lines.closure import (
    closure_correction,
    consistent_values,
    group_classes,
    junction_closed,
    row_sums,
)
from monge.core.neighbors import range_search
from monge.core.shape import ShapeFunctionError, ShapeFunctions, shape_functions, support_radius
from monge.core.transport import deformation_gradient, map_points, push_line
from monge.errors import NumericalError

__all__ = [
    "SHAPES",
    "LineStencil",
    "NodelessMonopole",
    "closedness_residual",
    "line_spacing",
    "line_stencil",
    "multiplicity_classes",
    "push_forward",
    "unit_rows",
]

SHAPES = ("lme", "gaussian")
_CONE = 0.5  # a neighbour enters a stencil if |s| >= _CONE |x_c - x_a| (within 60 degrees)
_CONE_WIDE = (0.25, 0.0)  # the cones of a row whose offsets in _CONE do not span its
# line element (_unspanned), tried in turn
SENSE = -0.3  # ... and its line element is within ~107 degrees of the row's (so that a line
# turning a right-angled corner stays connected, and the other side of a loop does not enter)


class NodelessMonopole(NumericalError):
    """A monopole with no transport node of its line within its support (``index``): its
    line shape functions do not exist."""

    def __init__(self, index: int, x) -> None:
        super().__init__(f"monopole {index} at {np.round(x, 6).tolist()} has no transport "
                         "node within its support")
        self.index = index


WILD_ROW = 1e3
# a class of monopoles is a closed line where |sum xi| <= CLOSED_RTOL x its length: its columns
# are then closed by the stencil (a line open by more is not, and its content is not kept)
CLOSED_RTOL = 1e-10


def wildest_row(stencil: LineStencil, x: np.ndarray, xi: np.ndarray,
                limit: float = WILD_ROW) -> int | None:
    """The row of ``stencil`` whose closure went wild, or None: the largest term
    |W_ac| |x_c - x_a| / |xi_a| of a row, where it exceeds ``limit``.

    The terms of a consistent row sum to xi_a (sum_c W_ac (x_c - x_a) = xi_a), each of the
    order of |xi_a|: at most 13 on examples/frank_read_emission.toml through its pinch-offs.
    Where one row cannot be made consistent with its nodes (the first free monopole past a
    pin, its element across the line through the positions, with only the pins and two
    nodes 9 a away in its cone), the least-change closure of its class goes nearly singular
    and every row of the class takes terms of 1e3-1e6 (measured: 1.6e6 at t = 9 476, the
    whole source's map then reversing line elements at any step size)."""
    W = stencil.W.tocsr()
    if W.nnz == 0:
        return None
    rows = np.repeat(np.arange(W.shape[0]), np.diff(W.indptr))
    d = np.linalg.norm(x[stencil.nodes[W.indices]] - x[rows], axis=1)
    term = np.abs(W.data) * d / np.maximum(np.linalg.norm(xi[rows], axis=1),
                                           np.finfo(float).tiny)
    k = int(np.argmax(term))
    return int(rows[k]) if term[k] > limit else None


@dataclass(frozen=True)
class LineStencil:
    """The transport operator of one configuration.

    ``W`` (M x n CSR, monopoles by nodes) holds W_ac = xi_a . grad N_c(x_a) and ``N`` the
    values N_c(x_a); ``sf`` is the same operator as core shape functions (values, tangential
    gradients); ``nodes`` are the monopoles that carry the map.  ``classes`` numbers the
    distinct multiplicities (and lines), ``closed`` says which classes form closed lines (their
    column conditions are imposed when ``corrected``), ``defect`` is the largest violation of
    the conditions the stencil was built to satisfy, relative to the line-element size.
    """

    W: sp.csr_matrix
    N: sp.csr_matrix
    sf: ShapeFunctions
    nodes: np.ndarray
    classes: np.ndarray
    closed: np.ndarray
    corrected: bool
    defect: float
    shape: str = "lme"

    @property
    def n(self) -> int:
        return self.W.shape[1]


def multiplicity_classes(b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ids of the distinct multiplicities b_a (exact equality) and the values themselves.

    >>> ids, uniq = multiplicity_classes(np.array([[1.0, 0, 0], [0, 1, 0], [1, 0, 0]]))
    >>> ids.tolist(), uniq.shape
    ([1, 0, 1], (2, 3))
    """
    if b.shape[0] == 0:
        return np.zeros(0, dtype=np.int64), np.zeros((0, 3))
    uniq, ids = np.unique(b, axis=0, return_inverse=True)
    return ids.reshape(-1).astype(np.int64), uniq


def unit_rows(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit tangents and lengths of the line elements (rows of ``v``); a zero one is an error."""
    n = np.linalg.norm(v, axis=1)
    if not np.all(n > 0):
        a = int(np.flatnonzero(~(n > 0))[0])
        raise NumericalError(f"monopole {a} has a zero line element")
    return v / n[:, None], n


def _pattern(x, t, cls, nodes, h_nodes, gamma, tol, fixed=None, mult=None):
    """Stencil pattern: rows a (monopoles), columns c (nodes), offsets d = x_c - x_a and their
    tangential parts s = t_a . d, as flat arrays sorted by row.  A fixed (pinned) node enters
    the rows of free monopoles whatever its sense: a pinned monopole keeps its line element
    while the line leaving it turns (a bowing source turns by 90 degrees and more at its
    pins), and it must stay their anchor."""
    m = x.shape[0]
    xn = x[nodes]
    radius = support_radius(h_nodes, gamma, tol)
    indptr, indices = range_search(x, xn, radius)
    rows = np.repeat(np.arange(m), np.diff(indptr))
    cols = indices
    d = xn[cols] - x[rows]
    s = np.einsum("ki,ki->k", d, t[rows])
    dist = np.linalg.norm(d, axis=1)
    sense = np.einsum("ki,ki->k", t[nodes[cols]], t[rows]) > SENSE
    if fixed is not None:
        sense |= fixed[nodes[cols]] & ~fixed[rows]
    if mult is not None:  # a junction group: the sense of xi is a convention per multiplicity
        sense |= mult[nodes[cols]] != mult[rows]
    same = (cls[nodes[cols]] == cls[rows]) & sense
    own = nodes[cols] == rows
    keep = (same & (np.abs(s) >= _CONE * dist)) | own
    # A row must see its own line element in the span of its offsets: summing the rows' first
    # moments weighted by b_a, sum_a b_a (x) (sum_c W_ac d_ac) = sum_c R_c (x) x_c = 0 once the
    # columns are closed, so sum_a b_a (x) P_a xi_a = 0 (P_a onto the span of row a's offsets)
    # is necessary, while only sum_a b_a (x) xi_a = 0 holds.  A row with nodes only across its
    # tangent (next to a junction, where the other arms leave at wide angles, the cone held a
    # single close node) broke that, and the closure stalled at a defect of 0.05 (the BCC
    # junction grain at t = 124).  Such rows take nodes from wider cones.
    for cone in _CONE_WIDE:
        bad = _unspanned(rows[keep], d[keep], t, m)
        if not np.any(bad):
            break
        keep |= bad[rows] & same & (np.abs(s) >= cone * dist)
    rows, cols, d, s = rows[keep], cols[keep], d[keep], s[keep]
    order = np.lexsort((cols, rows))
    rows, cols, d, s = rows[order], cols[order], d[order], s[order]
    indptr = np.zeros(m + 1, dtype=np.int64)
    np.add.at(indptr, rows + 1, 1)
    np.cumsum(indptr, out=indptr)
    return indptr, rows, cols, d, s


def _unspanned(rows, d, t, m, limit=0.5):
    """Rows whose unit tangent t_a has a part above ``limit`` outside the span of their offsets
    d (directions in which the offsets spread by more than 1e-10 of the widest, as the closure
    counts them: :func:`monge.core.lines.closure.closure_correction`)."""
    S = row_sums(rows, d[:, :, None] * d[:, None, :], m)
    ev, E = np.linalg.eigh(S)
    live = ev > 1e-10 * np.maximum(ev[:, 2:3], 1e-300)
    tp = np.einsum("ai,aij->aj", t, E)
    out = np.sqrt(np.maximum(1.0 - np.sum(np.where(live, tp * tp, 0.0), axis=1), 0.0))
    return out > limit


def line_spacing(
    x: np.ndarray, xi: np.ndarray, cls: np.ndarray | None = None, reach=None
) -> np.ndarray:
    """Distance from each monopole to its second-nearest neighbour of the same multiplicity
    and sense (within ``reach``, default 4 |xi|; |xi_a| where there is none): the local
    spacing along the line.

    >>> from monge.core.lines.curves import circular_loop
    >>> x, b, xi = circular_loop([0, 0, 0], [0, 0, 1], 10.0, [1.0, 0, 0], 64)
    >>> bool(np.allclose(line_spacing(x, xi), np.linalg.norm(x[1] - x[0])))
    True
    """
    m = x.shape[0]
    cls = np.zeros(m, np.int64) if cls is None else cls
    t, length = unit_rows(xi)
    indptr, indices = range_search(x, x, 4.0 * length if reach is None else reach)
    rows = np.repeat(np.arange(m), np.diff(indptr))
    d = np.linalg.norm(x[indices] - x[rows], axis=1)
    ok = (indices != rows) & (cls[indices] == cls[rows]) & (
        np.einsum("ki,ki->k", t[indices], t[rows]) > 0.0)
    d = np.where(ok, d, np.inf)
    out = length.copy()
    order = np.lexsort((d, rows))
    rs, ds = rows[order], d[order]
    first = np.searchsorted(rs, np.arange(m))
    second = first + 1
    has = (second < rs.shape[0]) & (rs[np.minimum(second, rs.shape[0] - 1)] == np.arange(m))
    vals = ds[np.minimum(second, ds.shape[0] - 1)]
    sel = has & np.isfinite(vals)
    out[sel] = vals[sel]
    return out


def _lme_line(indptr, cols, s, hk, gamma, tol, skip=None, fallback=False):
    """1-D LME shape functions at s = 0 on each row's projected neighbours (one core call).

    Rows in ``skip`` (pinned monopoles, whose rows are zero anyway) are left out of the core
    call and get N = 0, dN = 0.  With ``fallback``, rows where the LME does not exist are left
    out too and returned as a mask (the caller gives them another shape function); without
    it they raise.  Returns N, dN and that mask (None without ``fallback``)."""
    m = indptr.shape[0] - 1
    N = np.zeros(cols.shape[0])
    dN = np.zeros(cols.shape[0])
    live = np.ones(m, bool) if skip is None else ~np.asarray(skip, bool)
    failed = np.zeros(m, bool) if fallback else None
    try:
        _lme_rows(indptr, s, hk, gamma, tol, live, N, dN)
    except ShapeFunctionError as exc:
        if not fallback:
            raise _no_line_lme(exc) from None
        # each row is its own problem: the others come out the same without these
        failed[np.flatnonzero(live)[exc.points]] = True
        try:
            _lme_rows(indptr, s, hk, gamma, tol, live & ~failed, N, dN)
        except ShapeFunctionError as exc2:
            raise _no_line_lme(exc2) from None
    return N, dN, failed


def _lme_rows(indptr, s, hk, gamma, tol, live, N, dN):
    """The line LME of the rows in ``live`` into N, dN; raises ShapeFunctionError, with the
    failing points numbered among the live rows."""
    rows_live = np.flatnonzero(live)
    if rows_live.size == 0:
        return
    counts = np.diff(indptr)[rows_live]
    entries = np.concatenate([np.arange(indptr[a], indptr[a + 1]) for a in rows_live]) \
        if rows_live.size < live.shape[0] else np.arange(N.shape[0])
    sub_ptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    cand = (sub_ptr, np.arange(entries.size, dtype=np.int64))
    try:
        sf = shape_functions(np.zeros((rows_live.size, 1)), s[entries][:, None], gamma=gamma,
                             h=hk[entries], tol=tol, candidates=cand)
    except ShapeFunctionError as exc:
        exc.row = int(rows_live[exc.point])
        raise
    # sf drops zero weights: map its entries back onto the pattern
    N[entries[sf.indices]] = sf.values
    dN[entries[sf.indices]] = sf.gradients[:, 0]


def _no_line_lme(exc) -> NumericalError:
    return NumericalError(
        f"line shape functions at monopole {exc.row}: {str(exc).split(': ', 1)[-1]} "
        "(a monopole needs neighbours on both sides along its line within the support; "
        "is the line open, or the spacing larger than the support?)")


def _gaussian(rows, d, s, hk, gamma, m, prior=None):
    """The seeds' max-ent Gaussian N_c = exp(-beta_c |x - x_c|^2)/Z and its derivative along t_a
    (``hk``: the spacing of each entry's node; ``prior``: weights of the nodes, fixed in x)."""
    beta = gamma / hk ** 2
    w = np.exp(-beta * np.einsum("ki,ki->k", d, d))
    if prior is not None:
        w = w * prior
    Z = np.bincount(rows, weights=w, minlength=m)
    N = w / Z[rows]
    # d/ds exp(-beta |x_a + s t - x_c|^2) at s = 0 is 2 beta s_c w
    g = 2.0 * beta * s
    mean = np.bincount(rows, weights=N * g, minlength=m)
    return N, N * (g - mean[rows])




def _line_classes(b: np.ndarray, line: np.ndarray | None, m: int) -> np.ndarray:
    """One class per multiplicity, or per (multiplicity, line label) when ``line`` is given."""
    cls, _ = multiplicity_classes(b)
    if line is not None and m:
        # one class per (multiplicity, line)
        _, cls = np.unique(np.stack([cls, np.asarray(line, np.int64)], axis=1), axis=0,
                           return_inverse=True)
        cls = cls.reshape(-1).astype(np.int64)
    return cls


def _support_sizes(x, xi, nodes, cls, length, h, h_factor) -> np.ndarray:
    """The nodal spacings h_c (docs/theory.md §2.6): ``h`` if given, else ``h_factor`` times the
    larger of |xi_c| and the distance to the second-nearest node on the line."""
    if h is None:
        sp_n = line_spacing(x[nodes], xi[nodes], cls[nodes],
                            reach=4.0 * max(_median_gap(x, nodes, length), 1e-300))
        return h_factor * np.maximum(length[nodes], sp_n)
    return np.broadcast_to(np.asarray(h, float), (nodes.shape[0],)).copy()


def _empty_stencil(nodes, cls, closure) -> LineStencil:
    e = sp.csr_matrix((0, 0))
    sf = ShapeFunctions(np.zeros(1, np.int64), np.zeros(0, np.int64), np.zeros(0),
                        np.zeros((0, 3)), np.zeros((0, 3)), 0)
    return LineStencil(e, e, sf, nodes, cls, np.zeros(0, bool), bool(closure), 0.0)


def _plain_shape_functions(shape, closure, indptr, rows, cols, d, s, hk, gamma, tol, fx, m):
    """N_ac and dN_c/ds of the line LME (docs/theory.md §2.2) or the Gaussian (§2.7), and the
    shape used: the Gaussian is the fall-back in the rows where the line LME does not exist
    (``"lme+gaussian"``).

    The fall-back is per row: each row is the map evaluated at one monopole, corrected to
    consistency and closed afterwards like any other (:func:`_one_map`, the closure), so the
    other rows keep the LME.  It was global (every row Gaussian as soon as one failed), and a
    monopole without nodes on one side, at the cusp that a Frank-Read source leaves, put the
    whole configuration on the Gaussian step after step: the emitted loop, 100 a away,
    rippled and tore (docs/dislocations.md "Repeated emission")."""
    if shape == "gaussian":
        N, dN = _gaussian(rows, d, s, hk, gamma, m)
        return N, dN, shape
    N, dN, failed = _lme_line(indptr, cols, s, hk, gamma, tol, fx, fallback=closure)
    if failed is None or not failed.any():
        return N, dN, shape
    # a monopole with nodes on one side only (a distorted or collapsing loop, a cusp): the
    # Gaussian stencil always exists, and the closure makes it exact all the same
    sub = failed[rows]  # every entry of those rows, so the Gaussian's sums run over them all
    N[sub], dN[sub] = _gaussian(rows[sub], d[sub], s[sub], hk[sub], gamma, m)
    return N, dN, "lme+gaussian"


def _one_map(N, dN, rows, cols, d, s, t, nodes, fx, m, ell, order, reach=None):
    """Values corrected to reproduce linear fields and their exact derivative along the line,
    so that positions and line elements are pushed forward by one and the same map
    (docs/theory.md §6.4; docs/dislocations.md "Long runs", item 1).

    Next to a pinned node the line ends, its nodes lie on one side, and exactness would take
    extrapolating weights that make the line next to a pin turn much faster than its
    positions move: there the plain values are kept.  They are blended into the corrected
    ones by a partition of unity in the distance r from the nearest pinned node in the row,
    N = (1 - w) N_plain + w N_corr with w(r) a C1 smoothstep from 0 at r <= 0.6 reach to 1 at
    r >= reach (``reach``: the support radius, where the pinned node leaves the row), and
    the derivative is that of the blended field, dN = (1 - w) dN_plain + w dN_corr
    + w'(r) dr/ds (N_corr - N_plain).  A switch (plain in every row that reaches a pinned
    node) is a jump of O(1) in the map at the support radius of the pins: a pinned source
    kinked there (docs/dislocations.md "Line-free scheme", "Pinned lines")."""
    Nc, dNc = consistent_values(N, dN * ell, rows, d / ell, t, m, s / ell, order)
    dNc = dNc / ell
    pin_entry = fx[nodes[cols]] & ~fx[rows]
    if not np.any(pin_entry):
        return Nc, dNc
    if _BLEND == "switch" or reach is None:
        near_pin = np.zeros(m, bool)
        near_pin[rows[pin_entry]] = True
        return np.where(near_pin[rows], N, Nc), np.where(near_pin[rows], dN, dNc)
    if _BLEND == "all":
        return Nc, dNc
    # distance from each row to its nearest pinned node, and its derivative along t_a
    dist = np.linalg.norm(d, axis=1)
    k_pin = np.flatnonzero(pin_entry)
    r = np.full(m, np.inf)
    np.minimum.at(r, rows[k_pin], dist[k_pin])
    best = np.full(m, -1, np.int64)
    hit = dist[k_pin] == r[rows[k_pin]]
    best[rows[k_pin[hit]]] = k_pin[hit]
    drds = np.zeros(m)
    has = best >= 0
    drds[has] = -s[best[has]] / np.maximum(dist[best[has]], 1e-300)
    r0 = np.full(m, np.inf)
    r0[has] = reach[cols[best[has]]]
    with np.errstate(invalid="ignore"):  # rows that reach no pinned node: r = r0 = inf
        z = np.clip((r - _LO * r0) / ((1.0 - _LO) * r0), 0.0, 1.0)
    z = np.where(np.isfinite(z), z, 1.0)
    w = z * z * (3.0 - 2.0 * z)
    dw = np.where((z > 0) & (z < 1), 6.0 * z * (1.0 - z) / ((1.0 - _LO) * r0), 0.0) * drds
    wk, dwk = w[rows], dw[rows]
    return (1.0 - wk) * N + wk * Nc, (1.0 - wk) * dN + wk * dNc + dwk * (Nc - N)


_MIRROR_ROWS = 3.0  # rows within this many support radii of a point pin take its mirrors
_MIRROR_OUT = 2.0  # ... the mirrors of the nodes within this many, faded out from one
_LO = 0.6  # the blend starts at _LO x the support radius of the pinned node (0.5-0.75 measured)
_PIN_SHIFT = False  # u~ - (1 - g) u~(x_p) instead of g u~ (measurement switch)
_PIN_WEIGHT = "quadratic"  # g of _dirichlet_map; "hermite", "cubic", "linear": for measurements
# (all tore a Frank-Read source earlier: docs/dislocations.md "Pinned lines")
_BLEND = "blend"  # "switch" (the former rule) or "all" (corrected everywhere): for measurements


def _dirichlet_map(rows, cols, d, s, t, nodes, fx, m, ell, order, hk, gamma, radius,
                   turning=None):
    """The map held at zero at the pins: phi(x) = x + g(x) sum_free u_c N~_c(x), N~ the
    value-corrected Gaussian over the free nodes of the row and g = z (2 - z), z = min(r /
    ``radius``, 1), a C1 ramp in the distance r from the row's nearest pinned node (the
    weight-function way of imposing a homogeneous Dirichlet condition on a meshfree
    interpolant: Kantorovich; Rvachev's R-functions).  The pinned columns carry the rest of
    the partition of unity, (1 - g) P_p (P the Gaussian over the row's pinned nodes), so that
    sum_c N_c = 1 and sum_c W_ac = 0 still hold exactly; the map is not exact for affine
    motions of the pins themselves (it holds them), so rows with g < 1 are ``loose``: the
    closure imposes only their zero sums there.  Returns N, dN/ds and the loose rows."""
    pin_entry = fx[nodes[cols]]
    fe, pe = np.flatnonzero(~pin_entry), np.flatnonzero(pin_entry)
    N = np.zeros(rows.shape[0])
    dN = np.zeros(rows.shape[0])
    Nf, dNf = _gaussian(rows[fe], d[fe], s[fe], hk[fe], gamma, m)
    Nc, dNc = consistent_values(Nf, dNf * ell, rows[fe], d[fe] / ell, t, m, s[fe] / ell, order)
    dNc = dNc / ell
    # distance from each row to its nearest pinned node, and its derivative along t_a
    dist = np.linalg.norm(d, axis=1)
    r = np.full(m, np.inf)
    np.minimum.at(r, rows[pe], dist[pe])
    best = np.full(m, -1, np.int64)
    hit = dist[pe] == r[rows[pe]]
    best[rows[pe[hit]]] = pe[hit]
    has = best >= 0
    drds = np.zeros(m)
    drds[has] = -s[best[has]] / np.maximum(dist[best[has]], 1e-300)
    z = np.clip(np.where(np.isfinite(r), r, radius) / radius, 0.0, 1.0)
    # g = z (2 - z): linear at the pin, so that the line may turn about it (a pinned, not a
    # clamped end; the smoothstep 3 z^2 - 2 z^3, flat at the pin, let a kink next to the
    # pins grow to 40 degrees by h = 0.6 L), C1 at z = 1
    if _PIN_WEIGHT == "hermite":
        g = z * (1.0 + z - z * z)
        dg = np.where(z < 1, (1.0 + 2.0 * z - 3.0 * z * z) / radius, 0.0) * drds
    elif _PIN_WEIGHT == "cubic":
        g = 1.0 - (1.0 - z) ** 3
        dg = np.where(z < 1, 3.0 * (1.0 - z) ** 2 / radius, 0.0) * drds
    elif _PIN_WEIGHT == "linear":
        g = z
        dg = np.where(z < 1, 1.0 / radius, 0.0) * drds
    else:
        g = z * (2.0 - z)
        dg = np.where(z < 1, 2.0 * (1.0 - z) / radius, 0.0) * drds
    if _PIN_SHIFT:
        # u(x) = u~(x) - (1 - g) u~(x_p), x_p the nearest pin: zero at the pin, and exact
        # for every affine motion that vanishes there (a rotation about the pin), which
        # g u~ is not; N~_c(x_p) over the row's own free nodes, at fixed x_p
        xp_off = np.zeros((m, 3))
        xp_off[has] = d[best[has]]
        dq = d[fe] - xp_off[rows[fe]]
        sq = np.einsum("ki,ki->k", dq, t[rows[fe]])
        Pq, dPq = _gaussian(rows[fe], dq, sq, hk[fe], gamma, m)
        Np, _ = consistent_values(Pq, dPq * ell, rows[fe], dq / ell, t, m, sq / ell, order)
        N[fe] = Nc - (1.0 - g[rows[fe]]) * Np
        dN[fe] = dNc + dg[rows[fe]] * Np
    else:
        N[fe] = g[rows[fe]] * Nc
        dN[fe] = g[rows[fe]] * dNc + dg[rows[fe]] * Nc
    if pe.size:
        P, dP = _gaussian(rows[pe], d[pe], s[pe], hk[pe], gamma, m)
        N[pe] = (1.0 - g[rows[pe]]) * P
        dN[pe] = (1.0 - g[rows[pe]]) * dP - dg[rows[pe]] * P
    if turning is not None and np.any(turning):
        # a pin fixes a point, not a direction: its line element is pushed forward by the
        # one-sided derivative of the map along its tangent, towards the free line it ends
        # (g'(0) = 2 / radius, on the side sigma of the free nodes), so that it turns with
        # the line leaving it; its row still sums to zero (free N~ and pinned P both sum to
        # one), and the columns of the free nodes, summed with it, keep the content exact
        # (the plain weights: the corrected ones have sum N~ s = 0 by construction)
        side = np.bincount(rows[fe], weights=Nf * s[fe], minlength=m)
        sigma = np.where(side >= 0.0, 1.0, -1.0)
        tf = turning[rows[fe]] & fx[rows[fe]]
        dN[fe[tf]] = sigma[rows[fe[tf]]] * (2.0 / radius) * Nf[tf]
        if pe.size:
            tp = turning[rows[pe]] & fx[rows[pe]]
            has_free = np.bincount(rows[fe], minlength=m) > 0
            tp &= has_free[rows[pe]]
            dN[pe[tp]] = -sigma[rows[pe[tp]]] * (2.0 / radius) * P[tp]
    return N, dN, (g < 1.0) & ~fx


def _nodal_rows(x, t, cls, nodes, fx, m, ell, order, gamma, rows, cols, d, s, N, dN, nodal):
    """Next to a point pin the monopoles move as the nodes of nodal DDD do, by their own
    displacement, and the map of :func:`_dirichlet_map` takes over beyond (docs/dislocations.md
    "Pinned lines", "nodal rows"): phi = x + (1 - w) u_loc + w u_map, u_loc the value-corrected
    Gaussian of spacing ``h_loc`` (a fraction of the monopole spacing, so that its weights are
    nearly Kronecker's: N_loc(x_a) ~ delta_ac) over the row's nodes, pinned ones included with
    u = 0, and w a C1 smoothstep in the distance r from the nearest point pin, 0 for
    r <= ``r_in``, 1 for r >= ``r_out``.  Positions and line elements are pushed forward by
    this one field: dN = (1 - w) dN_loc + w dN_map + w'(r) dr/ds (N_map - N_loc).  Rows still
    sum to one (N) and zero (dN), so the closure keeps the content and closedness exact as
    before.  ``nodal`` = (point-pin mask, r_in, r_out, h_loc / ell)."""
    pins, r_in, r_out, h_rel = nodal
    pin_idx = np.flatnonzero(np.asarray(pins, bool) & fx)
    if pin_idx.size == 0:
        return N, dN
    rel = x[:, None, :] - x[pin_idx][None, :, :]
    dist = np.linalg.norm(rel, axis=2)
    near = np.argmin(dist, axis=1)
    r = dist[np.arange(m), near]
    rowmask = ~fx & (r < r_out) & (cls == cls[pin_idx[near]])
    if not np.any(rowmask):
        return N, dN
    z = np.clip((r - r_in) / (r_out - r_in), 0.0, 1.0)
    w = np.where(rowmask, z * z * (3.0 - 2.0 * z), 1.0)
    drds = np.einsum("ai,ai->a", rel[np.arange(m), near], t) / np.maximum(r, 1e-300)
    dw = np.where(rowmask & (z > 0) & (z < 1), 6.0 * z * (1.0 - z) / (r_out - r_in), 0.0) * drds
    e = np.flatnonzero(rowmask[rows])
    re = rows[e]
    hk = np.full(e.size, h_rel * ell)
    Nl, dNl = _gaussian(re, d[e], s[e], hk, gamma, m)
    Nl, dNl = consistent_values(Nl, dNl * ell, re, d[e] / ell, t, m, s[e] / ell, order)
    dNl = dNl / ell
    N, dN = N.copy(), dN.copy()
    we, dwe = w[re], dw[re]
    dN[e] = (1.0 - we) * dNl + we * dN[e] + dwe * (N[e] - Nl)
    N[e] = (1.0 - we) * Nl + we * N[e]
    return N, dN


def _mirror_map(x, t, cls, nodes, fx, hv, gamma, tol, m, ell, order, pins,
                rows, cols, d, s, N, dN, loose, Nplain):
    """The map at a point pin as an interpolation: the free line is continued through the pin
    by its point reflection, x' = 2 x_p - x, carrying the odd extension of the displacement,
    u(x') = -u(x) (the extension that vanishes at the pin; docs/dislocations.md "Pinned
    lines", "mirror nodes").

    Every free monopole within ``_MIRROR_ROWS`` support radii of a pin p (the radius of the
    pin's node) is a *pin row*: its nodes are the free nodes of its pattern, the mirrors
    through p of the free nodes within ``_MIRROR_OUT`` radii of it (taken by the same class,
    cone and sense rules; a mirror keeps the line element of its node, since the reflected
    curve, traced on through the pin, has the same tangent; its Gaussian weight faded out from
    1 at one radius, so that every row that reaches the pin sees a symmetric set, to 0 at
    ``_MIRROR_OUT``: without the fade-out a kink grew on a Frank-Read source where the rows
    stopped seeing mirrors) and the pin itself (u = 0); the other pinned nodes (a source's
    arms) leave these rows.  The Gaussian on this augmented set is
    value-corrected to reproduce linear fields (:func:`consistent_values`) and folded back onto
    the real columns, a mirror entering its node's column with the weight negated.  So the
    map interpolates from both sides of the pin instead of extrapolating from one (the
    Dirichlet map of :func:`_dirichlet_map` held its rows at zero by a weight g and
    extrapolated the rest), vanishes at the pin by symmetry, and is exact for every affine
    motion that vanishes there, u = A (x - x_p) (the odd extension of A (x - x_p) is
    A (x' - x_p)): rotations about the pin and stretches from it, which is how a pinned line
    moves next to its pin.  Translations are not reproduced (the pin holds), so the closure
    imposes in pin rows the first moments about the pin, sum_c W_ac (x_c - x_p) = xi_a, and
    not the zero sum: the pinned column takes up whatever the row sum needs (a large weight in
    the least change, and its displacement is zero), and the content stays exact through the
    column sums as before.

    Returns the new pattern and weights (rows sorted, duplicates where a node and its mirror
    enter one row), the offsets and tangential offsets for the closure, the loose rows and the
    plain weights for the closure's norm; None where no pin row exists."""
    n = nodes.shape[0]
    node_of = np.full(m, -1, np.int64)
    node_of[nodes] = np.arange(n)
    pin_idx = np.flatnonzero(np.asarray(pins, bool) & fx)
    pin_idx = pin_idx[node_of[pin_idx] >= 0]
    if pin_idx.size == 0:
        return None
    rho = np.asarray(support_radius(hv, gamma, tol), float)  # per node
    xp = x[pin_idx]
    Rp = rho[node_of[pin_idx]]
    rel = np.linalg.norm(x[:, None, :] - xp[None, :, :], axis=2) / Rp[None, :]
    near = np.argmin(rel, axis=1)
    prow = ~fx & (rel[np.arange(m), near] < _MIRROR_ROWS) & (cls == cls[pin_idx[near]])
    if not np.any(prow):
        return None
    # entries of the other rows stay as they are
    base = ~prow[rows]
    real = prow[rows] & ~fx[nodes[cols]]
    a_p = np.flatnonzero(prow)
    p_of = near[a_p]
    parts_r, parts_c, parts_d, parts_k = [rows[real]], [cols[real]], [d[real]], \
        [np.ones(int(real.sum()), np.int64)]
    parts_r.append(a_p)
    parts_c.append(node_of[pin_idx[p_of]])
    parts_d.append(xp[p_of] - x[a_p])
    parts_k.append(np.zeros(a_p.size, np.int64))
    parts_w = [np.ones(int(real.sum()) + a_p.size)]
    free_nodes = np.flatnonzero(~fx[nodes])
    for j in range(pin_idx.size):
        ar = a_p[p_of == j]
        rc = np.linalg.norm(x[nodes[free_nodes]] - xp[j], axis=1) / Rp[j]
        cand = free_nodes[rc < _MIRROR_OUT]
        if ar.size == 0 or cand.size == 0:
            continue
        # the mirrors fade out (a C1 smoothstep in the distance of their node from the pin,
        # from 1 at one support radius, where every row that reaches the pin sees them all,
        # to 0 at _MIRROR_OUT radii), so that no row sees a mirror appear or vanish
        z = np.clip((_MIRROR_OUT - rc[rc < _MIRROR_OUT]) / (_MIRROR_OUT - 1.0), 0.0, 1.0)
        taper = z * z * (3.0 - 2.0 * z)
        mpos = 2.0 * xp[j] - x[nodes[cand]]
        ip, ind = range_search(x[ar], mpos, rho[cand])
        rr = np.repeat(ar, np.diff(ip))
        cc = cand[ind]
        dv = mpos[ind] - x[rr]
        sv = np.einsum("ki,ki->k", dv, t[rr])
        ok = ((cls[nodes[cc]] == cls[rr]) & (np.abs(sv) >= _CONE * np.linalg.norm(dv, axis=1))
              & (np.einsum("ki,ki->k", t[nodes[cc]], t[rr]) > SENSE))
        parts_r.append(rr[ok])
        parts_c.append(cc[ok])
        parts_d.append(dv[ok])
        parts_k.append(np.full(int(ok.sum()), -1, np.int64))
        parts_w.append(taper[ind][ok])
    ra, ca, da, ka, wa = (np.concatenate(p) for p in (parts_r, parts_c, parts_d, parts_k,
                                                       parts_w))
    sa = np.einsum("ki,ki->k", da, t[ra])
    hk = hv[ca]
    Ng, dNg = _gaussian(ra, da, sa, hk, gamma, m, wa)
    Nc, dNc = consistent_values(Ng, dNg * ell, ra, da / ell, t, m, sa / ell, order)
    dNc = dNc / ell
    sign = np.where(ka < 0, -1.0, 1.0)
    Na, dNa = sign * Nc, sign * dNc
    # the pinned column: the rest of each row's sum (u = 0 there, so it moves nothing)
    mir = ka < 0
    extra = 2.0 * np.bincount(ra[mir], weights=Nc[mir], minlength=m)
    dextra = 2.0 * np.bincount(ra[mir], weights=dNc[mir], minlength=m)
    pin_e = ka == 0
    Na[pin_e] += extra[ra[pin_e]]
    dNa[pin_e] += dextra[ra[pin_e]]
    # offsets about the pin for the closure (the first moments of motions A (x - x_p))
    dl_a = np.where(pin_e[:, None], 0.0,
                    x[nodes[ca]] - xp[near[ra]]) / ell
    om_a = np.maximum(Ng, 1e-12)
    R = np.concatenate([rows[base], ra])
    order_k = np.argsort(R, kind="stable")
    cat = lambda u, v: np.concatenate([u, v])[order_k]  # noqa: E731
    rows_n = R[order_k]
    cols_n = cat(cols[base], ca)
    d_n = cat(d[base], da)
    dl_n = cat(d[base] / ell, dl_a)
    sl_n = cat(s[base] / ell, np.zeros(ra.size))  # no s^p conditions about a pin
    N_n = cat(N[base], Na)
    dN_n = cat(dN[base], dNa)
    om_n = cat(np.where(fx[rows[base]], 0.0, np.maximum(Nplain[base], 1e-12)), om_a)
    indptr = np.zeros(m + 1, dtype=np.int64)
    np.add.at(indptr, rows_n + 1, 1)
    np.cumsum(indptr, out=indptr)
    loose = loose & ~prow
    return indptr, rows_n, cols_n, d_n, dl_n, sl_n, N_n, dN_n, loose, om_n


def _sum_duplicates(indptr, rows, cols, W, N, n):
    """Merge the entries of one (row, column) pair (a node and its mirror) into one."""
    key = rows * n + cols
    uk, inv = np.unique(key, return_inverse=True)
    inv = inv.reshape(-1)
    if uk.size == key.size:
        return indptr, rows, cols, W, N
    r, c = uk // n, uk % n
    Wm = np.bincount(inv, weights=W, minlength=uk.size)
    Nm = np.bincount(inv, weights=N, minlength=uk.size)
    ip = np.zeros(indptr.shape[0], dtype=np.int64)
    np.add.at(ip, r + 1, 1)
    np.cumsum(ip, out=ip)
    return ip, r, c, Wm, Nm


def _closed_classes(cls, xi, length, fx) -> np.ndarray:
    """The classes that form closed lines (sum_a xi_a = 0, necessary for weak closedness,
    docs/theory.md §1.6) or end on fixed monopoles, whose nodes take up the flux."""
    ncls = int(cls.max()) + 1
    closed = np.zeros(ncls, dtype=bool)
    for c in range(ncls):
        sel = cls == c
        closed[c] = np.linalg.norm(xi[sel].sum(axis=0)) <= CLOSED_RTOL * length[sel].sum()
    if np.any(fx):
        for c in np.unique(cls[fx]):
            closed[c] = True
    return closed


def line_stencil(
    x: np.ndarray,
    b: np.ndarray,
    xi: np.ndarray,
    *,
    nodes: np.ndarray | None = None,
    fixed: np.ndarray | None = None,
    shape: str = "lme",
    gamma: float = 1.8,
    tol: float = 1e-6,
    h: np.ndarray | float | None = None,
    h_factor: float = 1.5,
    closure: bool = True,
    order: int = 1,
    values: bool = True,
    line: np.ndarray | None = None,
    pin_blend: bool = False,
    pin_radius: float | None = None,
    turning: np.ndarray | None = None,
    mirror: np.ndarray | None = None,
    groups: np.ndarray | None = None,
    nodal: tuple | None = None,
    metric: float = 1.0,
) -> LineStencil:
    """The transport operator of a monopole configuration on a set of nodes.

    N_ac = N_c(x_a) and W_ac = xi_a . grad N_c(x_a) for monopoles a and nodes c.

    Args:
        nodes: indices of the monopoles that are the nodes of the map (default: all).
        fixed: monopoles that do not move (pinned): their rows of N are zero.
        shape: ``"lme"`` (one-dimensional LME along each tangent, the default) or
            ``"gaussian"`` (the seeds' max-ent Gaussian).
        gamma, tol: locality beta = gamma/h^2 and support cut-off (docs/theory.md §2.2, §2.6).
        h: nodal spacing (number or one per node); default ``h_factor`` times the larger of
            |xi_c| and :func:`line_spacing` of the nodes (the distance to the second-nearest
            node on the line), so that every support reaches past the nearest node on each
            side even where the spacing is uneven.
        closure: correct the derivative stencil W to exact first-order consistency and weak
            closedness.
        values: also correct the values N to first-order consistency, so that positions are
            exact under affine motions (with closure), and build W from the derivative of
            the corrected field.  A monopole of a curved line lies outside the hull of its
            nodes in the normal direction, so this takes negative weights: the kernel's
            second moment along the line vanishes, an O(1) change of the LME weights.  Rows
            next to a pinned node keep the plain values.
        line: labels of the lines (loops) the monopoles belong to: a stencil takes only nodes
            of its own line (and multiplicity), and each line's columns are closed on their
            own.  Without it, two loops of one multiplicity within a support radius of each
            other (the three dislocation loops of the BCC grain example as they grow) share
            stencil entries: weights of 1% that move one loop with the nodes of the other, and
            weak links that make the closure nearly singular (its column sums stalled at
            ~1e-9).
        pin_blend: blend the plain values next to pinned nodes into the corrected ones by a
            partition of unity in the distance from the pin (:func:`_one_map`) instead of
            switching where the rows stop reaching it.  On for the line-free scheme of the
            dislocations (every monopole a node, where the switch kinked pinned lines); off by
            default, which keeps the line-based scheme's calibrated Frank-Read dynamics (with
            the blend its source at 0.95 tau_HL activated instead of coming to rest).
        pin_radius: hold the map at zero at the pinned nodes instead (:func:`_dirichlet_map`,
            with the Gaussian whatever ``shape``): the displacement field is g(r) times the
            value-corrected Gaussian interpolant of the free nodes, g rising linearly from 0
            at a pin to 1 at r = ``pin_radius``.  Set by the line-free scheme, where the
            Gaussian map, not interpolating at the pins, let kinks grow 1-3 a from them
            (docs/dislocations.md "Line-free scheme", "Pinned lines").
        turning: pinned monopoles (a mask) that fix a point, not a direction: with
            ``pin_radius``, their positions stay put but their line elements are pushed forward
            by the one-sided derivative of that map along their tangent, towards the free line
            they end (:func:`_dirichlet_map`); their rows enter the column sums, so the content
            stays exact.  Off in the dislocations solver (measured: a Frank-Read source tore
            earlier; docs/dislocations.md "Pinned lines").
        mirror: pinned monopoles (a mask) that are point pins: with ``pin_radius``, the rows
            whose support reaches one take mirror nodes of the free line reflected through
            it, with the displacement reflected (u' = -u), so that the map interpolates from
            both sides of the pin, vanishes there and is exact for affine motions that vanish
            there (:func:`_mirror_map`); other rows next to pinned nodes keep the map held at
            zero.
        groups: labels of junction groups (:func:`monge.core.lines.closure.junction_groups`):
            a stencil takes nodes of every multiplicity of its group (across multiplicities
            whatever their sense), and the columns of a group that mixes multiplicities are
            closed on the current itself, sum_a b_a W_ac = 0, where its tensor content
            vanishes (:func:`monge.core.lines.closure.junction_column_blocks`).
        nodal: (point-pin mask, r_in, r_out, h_loc / spacing): with ``pin_radius`` (and no
            ``mirror``), the monopoles within r_in of a point pin move by their own nodal
            displacement (a nearly Kronecker local interpolant), blended into the map held
            at zero by a C1 partition of unity up to r_out (:func:`_nodal_rows`).
        metric: the exponent p of the closure's least-change metric, sum dW^2 / N^p over the
            entries (N the plain weights): 1 changes each entry in proportion to its weight;
            smaller p spreads the change more evenly over a row (measured on the line-free
            Frank-Read source at 0.4 a: with p = 0.5 the kink of the support's scale that
            grows on its loop's front with p = 1 starts ~100 time units later and grows
            ~5x slower; docs/dislocations.md "Emission on the line-free scheme").

    Raises:
        NumericalError: a monopole whose line shape functions do not exist (no node on one
            side within the support).
    """
    if shape not in SHAPES:
        raise ValueError(f"shape must be one of {SHAPES}, got {shape!r}")
    x = np.ascontiguousarray(x, dtype=np.float64)
    xi = np.ascontiguousarray(xi, dtype=np.float64)
    m = x.shape[0]
    nodes = np.arange(m) if nodes is None else np.asarray(nodes, dtype=np.int64)
    n = nodes.shape[0]
    cls = _line_classes(b, line, m)
    mult, mixed = None, None
    if groups is not None and m:
        mult = cls
        cls, mixed = group_classes(cls, groups)
    t, length = unit_rows(xi)
    hv = _support_sizes(x, xi, nodes, cls, length, h, h_factor)
    if m == 0:
        return _empty_stencil(nodes, cls, closure)
    fx = np.zeros(m, bool) if fixed is None else np.asarray(fixed, bool)
    turn = None
    if turning is not None and pin_radius is not None:
        turn = np.asarray(turning, bool) & fx
    held = fx if turn is None else fx & ~turn  # rows of W held at zero
    indptr, rows, cols, d, s = _pattern(x, t, cls, nodes, hv, gamma, tol, fx, mult)
    if np.any(np.diff(indptr) == 0):
        a = int(np.flatnonzero(np.diff(indptr) == 0)[0])
        raise NodelessMonopole(a, x[a])
    N, dN, used = _plain_shape_functions(shape, closure, indptr, rows, cols, d, s, hv[cols],
                                         gamma, tol, fx, m)
    ell = float(np.median(length))
    Nplain = N
    loose = None
    mirrored = None
    if closure and values and pin_radius is not None and np.any(fx[nodes]):
        N, dN, loose = _dirichlet_map(rows, cols, d, s, t, nodes, fx, m, ell, order, hv[cols],
                                      gamma, pin_radius, turn)
        if nodal is not None and mirror is None:
            N, dN = _nodal_rows(x, t, cls, nodes, fx, m, ell, order, gamma, rows, cols, d, s,
                                N, dN, nodal)
        if mirror is not None:
            mirrored = _mirror_map(x, t, cls, nodes, fx, hv, gamma, tol, m, ell, order, mirror,
                                   rows, cols, d, s, N, dN, loose, Nplain)
    elif closure and values:
        N, dN = _one_map(N, dN, rows, cols, d, s, t, nodes, fx, m, ell, order,
                         support_radius(hv, gamma, tol) if pin_blend else None)
    if mirrored is not None:
        indptr, rows, cols, d, dl, sl, N, dN, loose, omega = mirrored
    else:
        dl, sl = d / ell, s / ell
        omega = np.where(fx[rows], 0.0, np.maximum(Nplain, 1e-12))
    if metric != 1.0:  # the closure's metric, whichever map made the plain weights
        omega = omega ** metric
    W = length[rows] * dN
    closed = _closed_classes(cls, xi, length, fx)
    if mixed is not None and np.any(mixed):
        closed = junction_closed(closed, mixed, cls, np.asarray(b, np.float64), xi, fx)
    if np.any(fx):
        # pinned monopoles neither move nor turn: their rows are zero, and their nodes (which
        # never move) take up the flux of the free lines that end on them
        W = np.where(held[rows], 0.0, W)
    if closure:
        W, defect = closure_correction(W, omega, rows, cols, dl, xi / ell, cls[nodes],
                                       closed, m, n, sl, order, fx, fx[nodes], loose,
                                       np.asarray(b, np.float64), mixed)
    else:
        # report the conditions the plain stencil satisfies by construction
        defect = float(np.abs(np.bincount(rows, weights=W, minlength=m)).max())
    N = np.where(fx[rows], 0.0, N)
    if mirrored is not None:
        indptr, rows, cols, W, N = _sum_duplicates(indptr, rows, cols, W, N, n)
    Wm = sp.csr_matrix((W, cols, indptr), shape=(m, n))
    Nm = sp.csr_matrix((N, cols, indptr), shape=(m, n))
    grads = t[rows] * (W / length[rows])[:, None]
    sf = ShapeFunctions(indptr, cols.astype(np.int64), N, grads, np.zeros((m, 3)), n)
    return LineStencil(Wm, Nm, sf, nodes, cls, closed, bool(closure), defect, used)


def _median_gap(x, nodes, length):
    """A length scale for the node search: the mean node spacing if the nodes were evenly
    spread over the lines."""
    return float(length.sum() / max(nodes.shape[0], 1))



def push_forward(
    stencil: LineStencil, x: np.ndarray, xi: np.ndarray, dx: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The push-forward of the measure by phi(x) = x + sum_c dx_c N_c(x), with the core's
    :func:`~monge.core.transport.map_points`, :func:`~monge.core.transport.deformation_gradient` and
    :func:`~monge.core.transport.push_line`: x_a' = phi(x_a), xi_a' = grad phi(x_a) xi_a.

    ``dx`` are the nodal displacements of the map (the unknowns of a step); b is not touched
    (it is not even an argument).
    """
    u = np.ascontiguousarray(dx, dtype=np.float64)
    dF = deformation_gradient(stencil.sf, u)
    return map_points(stencil.sf, x, u), push_line(xi, dF)


def closedness_residual(stencil: LineStencil, b: np.ndarray) -> np.ndarray:
    """R_c = sum_a b_a (xi_a . grad N_c(x_a)) for every test function (node) c, (n, 3)."""
    return np.asarray(stencil.W.T @ np.asarray(b, dtype=np.float64))

