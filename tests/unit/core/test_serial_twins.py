"""The serial twins of the core's threaded kernels (issue 19, "Small runs"): the range search in
one serial pass, the cell grid without numpy, the Verlet test in one call and the serial LME
kernel must give what the threaded forms give, bit for bit (the order of every list and every
sum included), so that which one runs (the cloud's size, the thread count) changes no result."""

import numpy as np
import pytest

from monge.core import neighbors, shape
from monge.core.arrays import pad_vectors


def cloud(dim, n, P, seed, spread=1.0):
    rng = np.random.default_rng(seed)
    nodes = rng.random((n, dim))
    points = rng.random((P, dim)) * 1.2 * spread - 0.1
    return points, nodes, rng


def grid_numpy(P, X, rmax):
    """The cell grid as the numpy form of neighbors._cells computed it."""
    lo = np.minimum(X.min(axis=0), P.min(axis=0) if P.shape[0] else X.min(axis=0))
    hi = np.maximum(X.max(axis=0), P.max(axis=0) if P.shape[0] else X.max(axis=0))
    extent = np.maximum(hi - lo, 0.0)
    ncell = np.maximum(1, np.floor(extent / rmax)).astype(np.int64)
    while np.prod(ncell) > 8 * (X.shape[0] + P.shape[0]) + 1000:
        ncell = np.maximum(1, ncell // 2)
    inv_cell = np.where(extent > 0, ncell / np.where(extent > 0, extent, 1.0), 0.0)
    return lo, inv_cell, ncell


@pytest.mark.parametrize("dim", [1, 2, 3])
@pytest.mark.parametrize("rmax", [0.07, 1e-4, 5.0])
def test_grid_is_the_numpy_grid(dim, rmax):
    """Every cell count and bound, including the cap on tiny radii and a flat direction."""
    points, nodes, _ = cloud(dim, 200, 150, dim)
    nodes[:, -1] = 0.5  # a flat direction of the nodes (the points still span it)
    P, X = pad_vectors(points), pad_vectors(nodes)
    lo, inv, nc, ok = neighbors._grid(P, X, rmax)
    assert ok
    lo2, inv2, nc2 = grid_numpy(P, X, rmax)
    assert np.array_equal(lo, lo2) and np.array_equal(inv, inv2) and np.array_equal(nc, nc2)
    lo, inv, nc, ok = neighbors._grid(P[:0], X, rmax)  # no points
    assert ok and np.array_equal(nc, grid_numpy(P[:0], X, rmax)[2])


@pytest.mark.parametrize("dim", [1, 2, 3])
@pytest.mark.parametrize("per_point", [False, True])
def test_serial_range_search_is_the_threaded_one(dim, per_point):
    """The same lists in the same order; rows longer than the first guess of the serial list
    (8 a point) make it grow."""
    points, nodes, rng = cloud(dim, 400, 300, 10 + dim)
    for scale in (0.05, 0.3):  # ~10 and ~60 neighbours a point in 2D
        radius = scale * (0.5 + rng.random(400))
        prad = scale * rng.random(300) if per_point else None
        P, X = pad_vectors(points), pad_vectors(nodes)
        a = neighbors._search_serial(P, X, radius, neighbors._NO_RADII if prad is None
                                     else prad)
        assert a[3]
        b = neighbors._search_threaded(P, X, radius, prad)
        assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
        assert np.array_equal(neighbors.range_search(points, nodes, radius, prad)[1], b[1])


def test_serial_range_search_declines_what_the_numpy_form_decides():
    points, nodes, _ = cloud(2, 50, 40, 3)
    P, X = pad_vectors(points), pad_vectors(nodes)
    radius = np.full(50, 0.2)
    assert not neighbors._search_serial(P, X, np.zeros(50), neighbors._NO_RADII)[3]
    radius_nan = radius.copy()
    radius_nan[7] = np.nan
    assert not neighbors._search_serial(P, X, radius_nan, neighbors._NO_RADII)[3]
    with pytest.raises(ValueError, match="positive and finite"):
        neighbors.range_search(points, nodes, radius_nan)
    P[3, 0] = np.nan  # a non-finite point: the threaded form decides
    assert not neighbors._search_serial(P, X, radius, neighbors._NO_RADII)[3]


def verlet_numpy(points, old_p, nodes, old_n, radius, old_r, prad, old_pr):
    dp = neighbors._max_shift(points, old_p)
    dn = neighbors._max_shift(nodes, old_n)
    dr = float(np.max(radius - old_r, initial=0.0))
    dr = max(dr, float(np.max(prad - old_pr, initial=0.0)))
    return dp + dn + max(dr, 0.0)


@pytest.mark.parametrize("nan_in", [None, "radius", "prad", "both"])
def test_verlet_test_in_one_call_is_the_numpy_test(nan_in):
    """The same number, NaN cases included (numpy's max keeps a NaN, Python's max of the two
    growths keeps the first one's)."""
    rng = np.random.default_rng(5)
    a = [rng.random((30, 2)), rng.random((30, 2)), rng.random((40, 2)), rng.random((40, 2)),
         rng.random(40), rng.random(40), rng.random(30), rng.random(30)]
    if nan_in in ("radius", "both"):
        a[4][3] = np.nan
    if nan_in in ("prad", "both"):
        a[6][5] = np.nan
    got = neighbors._verlet_used(*a)
    want = verlet_numpy(*a)
    assert (np.isnan(got) and np.isnan(want)) or got == want


def test_connectivity_rebuilds_where_it_did():
    """Verlet lists reused and rebuilt at the same steps as the numpy test would decide."""
    rng = np.random.default_rng(1)
    nodes = rng.random((300, 2))
    points = rng.random((200, 2))
    conn = neighbors.Connectivity(skin=0.03)
    conn.candidates(points, nodes, 0.1, np.full(200, 0.05))
    builds = [conn.builds]
    for _ in range(12):
        saved = conn.saved()
        points = points + 0.004 * rng.standard_normal(points.shape)
        nodes = nodes + 0.004 * rng.standard_normal(nodes.shape)
        used = verlet_numpy(points, saved["points"], nodes, saved["nodes"],
                            np.full(300, 0.1), saved["radius"], np.full(200, 0.05),
                            saved["point_radius"])
        conn.candidates(points, nodes, 0.1, np.full(200, 0.05))
        builds.append(conn.builds)
        assert (builds[-1] > builds[-2]) == (not used <= conn.skin)
    assert 1 < conn.builds < 13


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_serial_lme_kernel_is_the_threaded_one(dim):
    """Values, gradients, λ and status bit for bit, for a warm start far from λ* (some points
    do not converge: their status too), nodal and per-point β, and any chunking."""
    rng = np.random.default_rng(20 + dim)
    m = {1: 40, 2: 9, 3: 5}[dim]
    g = np.stack(np.meshgrid(*[np.linspace(0, 1, m)] * dim, indexing="ij"), -1).reshape(-1, dim)
    h = 1.0 / (m - 1)
    nodes = g + rng.normal(scale=0.05 * h, size=g.shape)
    x = rng.uniform(0.05, 0.95, (150, dim))
    x[:3] = nodes[:3]  # points on nodes
    x[3] = 2.0  # outside the hull: not converged, or no support
    beta = 1.8 / (h * (1 + 0.2 * rng.random(nodes.shape[0]))) ** 2
    pbeta = np.where(rng.random(150) < 0.5, np.inf, 1.8 / (1.3 * h) ** 2)
    indptr, indices = neighbors.range_search(x, nodes, 3.0 * h)
    lam0 = rng.normal(scale=2.0 / h, size=(150, dim))
    maxrow = int(np.max(np.diff(indptr)))
    X3, x3 = pad_vectors(nodes), pad_vectors(x)

    def run_all():
        outs = []
        for kind, nch in (("serial", 0), ("threaded", 1), ("threaded", 7), ("threaded", 16)):
            lam = lam0.copy()
            values = np.zeros(indices.shape[0])  # what a failed point leaves: the same zeros
            grads = np.zeros((indices.shape[0], dim))
            status = np.zeros(150, dtype=np.int64)
            args = (x3, X3, beta, pbeta, indptr, indices, np.log(1e-6), lam, 100, 1e-10,
                    values, grads, status)
            if kind == "serial":
                shape._lme_serial(*args, maxrow)
            else:
                shape._lme_kernel(*args, nch, maxrow)
            outs.append((values, grads, lam, status))
        return outs

    def same(outs):
        return all(np.array_equal(a, b) for o in outs[1:] for a, b in zip(outs[0], o,
                                                                       strict=True))

    outs = run_all()
    assert (outs[0][3] == 0).sum() > 100 and (outs[0][3] != 0).any()
    if not same(outs):
        # numba's build loaded from its cache and the build it compiles in the process round
        # some of _lme_points' contracted multiply-adds differently (docs/performance.md,
        # session 25: 2.7 % of this case's entries, by <= 3e-18 of the largest), so the twins
        # are compared as builds of one kind: both compiled here.
        shape._lme_serial.recompile()
        shape._lme_kernel.recompile()
        outs = run_all()
        assert same(outs)
