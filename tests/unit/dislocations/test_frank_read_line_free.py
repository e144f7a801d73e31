"""The line-free Frank-Read source (issue 18, "Frank-Read"): the map at a point pin.

``line_stencil(pin_radius=R, mirror=pins)`` (monge.core.lines.stencil._mirror_map) continues
the free line through each point pin by its point reflection x' = 2 x_p - x, carrying the odd
extension of the displacement, u(x') = -u(x), so that every row whose support reaches the pin
has nodes on both sides of it and the map interpolates there instead of extrapolating.
Independent references: affine motions that vanish at the pin, u = A (x - x_p) (the odd
extension of A (x - x_p) is A (x' - x_p), so the map must reproduce them exactly, positions
and line elements), and the exact sums of line elements (the content sum_a b_a (x) xi_a,
bounded by the worst-case round-off of its floating-point sum).  What the source does with
this map is measured in docs/dislocations.md ("Pinned lines", "mirror nodes").

The pinned corner (docs/dislocations.md "the pinned corner"): the symmetry of an arm's near
field about its pin (exact for the straight arm), the back-stress of circular arcs through the
pins against the same field at half the monopole spacing (the midpoint rule of a kernel of core
a), and the content of the alternative corners (exact sums).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from monge.core.lines import closedness_residual, line_stencil, push_forward
from monge.verification.dislocations import (
    SOURCE_LENGTH,
    SOURCE_MATERIAL,
    content_roundoff,
    frank_read_source_case,
)


def pinned_arc(radius=12.0, span=2.6, n=90, eps=0.05):
    """A circular arc of the (001) plane (b = e_y), its ends two short pinned monopoles (the
    pins of a source, |xi| = eps), closed by a pinned straight return side below the plane
    (so that the line is closed and its columns are closed with it)."""
    th = np.linspace(-span / 2, span / 2, n + 1)
    pts = radius * np.stack([np.cos(th), np.sin(th), 0 * th], axis=1)
    mid = 0.5 * (pts[1:] + pts[:-1])
    xi = pts[1:] - pts[:-1]
    a, c = pts[0], pts[-1]
    ta, tc = xi[0] / np.linalg.norm(xi[0]), xi[-1] / np.linalg.norm(xi[-1])
    # the pins: short elements at the very ends, the arc's first and last pieces shortened
    x = np.vstack([[a + 0.5 * eps * ta], mid, [c - 0.5 * eps * tc]])
    xi = np.vstack([[eps * ta], xi, [eps * tc]])
    x[1] += 0.5 * eps * ta
    xi[1] -= eps * ta
    x[-2] -= 0.5 * eps * tc
    xi[-2] -= eps * tc
    # the return side, from c down to c - 30 e_z, across to a - 30 e_z, up to a
    def side(p, q, k):
        s = (np.arange(k) + 0.5) / k
        return p + s[:, None] * (q - p), np.tile((q - p) / k, (k, 1))
    depth = np.array([0.0, 0.0, -30.0])
    parts = [side(c, c + depth, 40), side(c + depth, a + depth, 40), side(a + depth, a, 40)]
    x = np.vstack([x] + [p[0] for p in parts])
    xi = np.vstack([xi] + [p[1] for p in parts])
    pinned = np.zeros(x.shape[0], bool)
    pinned[[0, n + 1]] = True
    pinned[n + 2:] = True
    b = np.tile([0.0, 1.0, 0.0], (x.shape[0], 1))
    return x, b, xi, pinned, np.array([0, n + 1])


def _stencil(x, b, xi, pinned, pins, mirror=True):
    point = np.zeros(x.shape[0], bool)
    point[pins] = True
    return line_stencil(x, b, xi, fixed=pinned, shape="gaussian", h=2.5, pin_radius=2.5,
                        mirror=point if mirror else None)


def test_the_mirror_map_is_exact_for_affine_motions_that_vanish_at_a_pin():
    """Rotations about the pin and stretches from it, u = A (x - x_p), move every monopole
    whose support reaches the pin exactly (positions x_a + A (x_a - x_p), line elements
    xi_a + A xi_a), the pins do not move, and the rows are a partition of unity with the pinned
    column (N to one, W to zero).  The map held at zero at the pins (the former rule) is not
    exact for these motions: it holds its rows by a weight g, so its error is O(1) of the
    motion."""
    x, b, xi, pinned, pins = pinned_arc()
    st = _stencil(x, b, xi, pinned, pins)
    free = ~pinned
    N, W = st.N.toarray(), st.W.toarray()
    np.testing.assert_allclose(N[free].sum(axis=1), 1.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(W[free].sum(axis=1), 0.0, rtol=0, atol=1e-12)
    assert not np.any(N[pinned]) and not np.any(W[pinned])
    rho = 2.5 * np.sqrt(-np.log(1e-6) / 1.8)  # the support radius of the pin
    errs_mirror, errs_held = [], []
    for p in pins:
        A = np.array([[0.003, -0.02, 0.0], [0.02, 0.005, 0.0], [0.0, 0.0, 0.0]])
        u = (x[st.nodes] - x[p]) @ A.T
        u[pinned[st.nodes]] = 0.0
        near = free & (np.linalg.norm(x - x[p], axis=1) < rho)
        assert near.sum() > 10
        for mirror, errs in ((True, errs_mirror), (False, errs_held)):
            s = st if mirror else _stencil(x, b, xi, pinned, pins, mirror=False)
            x1, xi1 = push_forward(s, x, xi, u)
            np.testing.assert_array_equal(x1[pinned], x[pinned])
            np.testing.assert_array_equal(xi1[pinned], xi[pinned])
            ex = np.abs(x1[near] - x[near] - (x[near] - x[p]) @ A.T).max()
            exi = np.abs(xi1[near] - xi[near] - xi[near] @ A.T).max()
            errs.append((ex / 0.02, exi / (0.02 * np.abs(xi[near]).max())))
    # round-off x the condition of the value correction (offsets ~ the support over the
    # spacing, ~1e2): 1e-12 relative to the motion
    assert max(max(e) for e in errs_mirror) < 1e-11, errs_mirror
    assert min(max(e) for e in errs_held) > 1e-2, errs_held


def _closed_and_content_kept(st, x, b, xi, pinned):
    """The free columns' closedness residual at round-off, and the content kept to round-off
    by a random displacement of the free nodes in the glide plane."""
    R = closedness_residual(st, b)
    free_cols = ~pinned[st.nodes]
    assert np.abs(R[free_cols]).max() < 1e-13
    rng = np.random.default_rng(7)
    u = np.zeros((st.n, 3))
    u[free_cols, :2] = rng.uniform(-0.3, 0.3, (int(free_cols.sum()), 2))
    x1, xi1 = push_forward(st, x, xi, u)
    np.testing.assert_allclose(b.T @ xi1, b.T @ xi, rtol=0, atol=4 * content_roundoff(b, xi))


def test_the_mirror_map_keeps_the_content_and_closedness_at_round_off():
    """Any displacement of the free nodes (here random, in the glide plane) changes the content
    sum_a b_a (x) xi_a by sum_c R_c (x) u_c: the closure makes the free columns' closedness
    residual R_c vanish to round-off, a mirror entering its node's column with its weight
    negated, so the content is conserved to round-off."""
    x, b, xi, pinned, pins = pinned_arc()
    st = _stencil(x, b, xi, pinned, pins)
    _closed_and_content_kept(st, x, b, xi, pinned)


@pytest.mark.parametrize("metric", [1.0, 0.5])
def test_the_closure_keeps_the_content_and_closedness_in_either_metric(metric):
    """``line_stencil(metric=p)``: the closure's least-change metric sum dW^2 / N^p changes
    which correction is chosen, not the conditions it meets: on the pinned arc with the map
    held at zero at the pins (the line-free scheme's), the free columns' closedness residual
    vanishes to round-off and a random displacement keeps the content to round-off, for the
    default p = 1 and for p = 0.5 (``transport.closure_metric``), whose W differs."""
    x, b, xi, pinned, pins = pinned_arc()
    st = line_stencil(x, b, xi, fixed=pinned, shape="gaussian", h=2.5, pin_radius=2.5,
                      metric=metric)
    _closed_and_content_kept(st, x, b, xi, pinned)
    if metric != 1.0:
        ref = line_stencil(x, b, xi, fixed=pinned, shape="gaussian", h=2.5, pin_radius=2.5)
        assert abs(st.W - ref.W).max() > 1e-6


def test_without_point_pins_the_mirror_map_is_the_map_held_at_zero():
    """``mirror`` with no pinned monopole among the masked ones leaves the map held at zero at
    the pins unchanged (the dipole's pinned stubs keep it)."""
    x, b, xi, pinned, pins = pinned_arc()
    none = np.zeros(x.shape[0], bool)
    a = line_stencil(x, b, xi, fixed=pinned, shape="gaussian", h=2.5, pin_radius=2.5,
                     mirror=none)
    c = _stencil(x, b, xi, pinned, pins, mirror=False)
    np.testing.assert_array_equal(a.W.toarray(), c.W.toarray())
    np.testing.assert_array_equal(a.N.toarray(), c.N.toarray())


def test_nodal_rows_move_the_line_next_to_a_pin_by_its_own_displacement():
    """``line_stencil(pin_radius=R, nodal=(pins, r_in, r_out, h_loc))`` (monge.core.lines.
    stencil._nodal_rows; docs/dislocations.md "Pinned lines", "nodal rows"): within r_in of a
    point pin every monopole is moved by its own nodal displacement, as the node next to a
    pinned node in nodal DDD, through a local Gaussian of spacing h_loc; beyond r_out the map
    held at zero is unchanged, bit for bit.  The rows stay a partition of unity (N to one, W
    to zero), so the closure keeps the columns closed and a random glide displacement keeps
    the content to the round-off of its sum."""
    x, b, xi, pinned, pins = pinned_arc()
    point = np.zeros(x.shape[0], bool)
    point[pins] = True
    r_in, r_out, h_rel = 1.5, 4.0, 0.5
    st = line_stencil(x, b, xi, fixed=pinned, shape="gaussian", h=2.5, pin_radius=2.5,
                      nodal=(point, r_in, r_out, h_rel))
    held = _stencil(x, b, xi, pinned, pins, mirror=False)
    free = ~pinned
    N, W = st.N.toarray(), st.W.toarray()
    np.testing.assert_allclose(N[free].sum(axis=1), 1.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(W[free].sum(axis=1), 0.0, rtol=0, atol=1e-12)
    r = np.min(np.linalg.norm(x[:, None, :] - x[pins][None, :, :], axis=2), axis=1)
    far = free & (r >= r_out)
    np.testing.assert_array_equal(N[far], held.N.toarray()[far])
    R = closedness_residual(st, b)
    free_cols = ~pinned[st.nodes]
    assert np.abs(R[free_cols]).max() < 1e-13
    rng = np.random.default_rng(7)
    u = np.zeros((st.n, 3))
    u[free_cols, :2] = rng.uniform(-0.3, 0.3, (int(free_cols.sum()), 2))
    x1, xi1 = push_forward(st, x, xi, u)
    np.testing.assert_array_equal(x1[pinned], x[pinned])
    np.testing.assert_allclose(b.T @ xi1, b.T @ xi, rtol=0, atol=4 * content_roundoff(b, xi))
    # own displacement: the local Gaussian gives a neighbour one spacing delta away at most
    # exp(-gamma (delta / h_loc)^2) of the monopole's own weight, on each side
    near = free & (r < r_in)
    assert near.sum() >= 8
    ell = float(np.median(np.linalg.norm(xi, axis=1)))
    delta = float(np.linalg.norm(x[3] - x[2]))
    leak = 2 * math.exp(-1.8 * (delta / (h_rel * ell)) ** 2)
    own = np.abs(x1[near] - x[near] - u[near]).max() / np.abs(u).max()
    assert own < leak, (own, leak)
    # the held-at-zero map moves them by a weighted mean of many nodes instead
    x0, _ = push_forward(held, x, xi, u)
    assert np.abs(x0[near] - x[near] - u[near]).max() / np.abs(u).max() > 3 * leak


def _chord_circle(R: float, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A circle of radius R in z = 0 cut into n equal chords: line elements the chords,
    positions their midpoints (where the line elements place them), b = e_x."""
    th = 2 * math.pi * np.arange(n + 1) / n
    v = R * np.stack([np.cos(th), np.sin(th), np.zeros_like(th)], axis=1)
    return 0.5 * (v[1:] + v[:-1]), np.tile([1.0, 0.0, 0.0], (n, 1)), np.diff(v, axis=0)


def test_positions_drawn_back_to_their_line_elements_keep_the_content_exactly():
    """``measure.resync_positions`` (docs/dislocations.md "Emission on the line-free scheme",
    session 22): the line elements are not touched, so the content sum_a b_a (x) xi_a is the
    same array bit for bit, and pinned monopoles stay put, bit for bit.  On a circle cut into
    chords with the monopoles at their midpoints (R = 10, 180 monopoles, three pinned) every
    link is satisfied, so nothing moves beyond round-off (the links' Laplacian has condition
    ~n^2).  A smooth offset of the positions, a radial wave of two periods round the loop
    (90 spacings, which one local sweep corrects by only ~(2 pi / 90)^2 = 0.5 % of it), and a
    single monopole pushed off the line are both drawn back by the rate, up to the weak tie
    to the old positions (RESYNC_TIE over the wave's eigenvalue, < 1e-6 of the offset).  A
    loop with no pin keeps its centroid to round-off."""
    from monge.solvers.dislocations import measure as ms

    R, n = 10.0, 180
    x, b, xi = _chord_circle(R, n)
    pinned = np.zeros(n, bool)
    pinned[:3] = True
    l = 2 * R * math.sin(math.pi / n)
    xi0 = xi.copy()
    rnd = 1e-16 * n**2 * R
    x1 = ms.resync_positions(x, b, xi, pinned, 2.5 * l, 0.5)
    np.testing.assert_array_equal(x1[pinned], x[pinned])
    assert np.abs(x1 - x).max() < rnd
    radial = x / np.linalg.norm(x, axis=1)[:, None]
    th = np.arctan2(x[:, 1], x[:, 0])
    for offset in (0.3 * l * np.sin(2 * th)[:, None] * radial,  # the smooth drift
                   np.where(np.arange(n)[:, None] == 90, 0.05 * l * radial, 0.0)):
        offset[pinned] = 0.0
        x2 = ms.resync_positions(x + offset, b, xi, pinned, 2.5 * l, 0.5)
        np.testing.assert_array_equal(x2[pinned], x[pinned])
        eps = np.abs(offset).max()
        assert np.abs(x2 - (x + 0.5 * offset)).max() < 1e-6 * eps + rnd
    np.testing.assert_array_equal(xi, xi0)  # the line elements, hence the content, untouched
    free = np.zeros(n, bool)
    wave = 0.2 * l * np.cos(3 * th)[:, None] * radial
    x3 = ms.resync_positions(x + wave, b, xi, free, 2.5 * l, 1.0)
    np.testing.assert_allclose(x3.mean(0), (x + wave).mean(0), rtol=0, atol=rnd)
    assert np.abs(x3 - x - (x + wave - x).mean(0)).max() < 1e-6 * 0.2 * l + rnd


def test_smoothing_the_line_elements_removes_a_zigzag_and_keeps_the_content():
    """``measure.smooth_line_elements`` (docs/dislocations.md "Emission on the line-free
    scheme"): on a circle cut into monopoles (R = 10, 180 of them, three pinned), an
    orientation that alternates by +-12 degrees from monopole to monopole is removed in one
    pass at rate 1 (the filter's factor 1 - rate sin^4(k/2) is zero at k = pi) up to the
    circle's own O(l (l/R)^2), away from the pins (whose neighbours are not smoothed); a
    period of four spacings keeps 1 - sin^4(pi/4) = 3/4 of its amplitude; the plain circle
    is changed by O(l (l/R)^2) only; the content is the same to its round-off bound, the
    pinned line elements are the same bits."""
    from monge.core.lines import circular_loop
    from monge.solvers.dislocations import measure as ms

    R, n = 10.0, 180
    x, b, xi = circular_loop([0, 0, 0], [0, 0, 1], R, [1.0, 0, 0], n)
    pinned = np.zeros(n, bool)
    pinned[:3] = True
    l = 2 * R * math.sin(math.pi / n)
    sag = l * (l / R) ** 2
    plain = ms.smooth_line_elements(x, b, xi, pinned, 2.5 * l, 1.0)
    assert np.abs(plain - xi).max() < sag
    nrm = np.cross([0, 0, 1.0], xi)  # in-plane normals, |nrm| = l
    inner = slice(8, n - 6)  # two spacings clear of the pins' free neighbours
    for period, kept in ((2, 0.0), (4, 0.75)):
        eps = math.radians(12) * math.sqrt(period / 2)
        phase = eps * np.cos(2 * math.pi * np.arange(n) / period + (period == 4) * math.pi / 4)
        phase[pinned] = 0.0
        xz = np.cos(phase)[:, None] * xi + np.sin(phase)[:, None] * nrm
        out = ms.smooth_line_elements(x, b, xz, pinned, 2.5 * l, 1.0)
        amp = np.abs(np.einsum("ai,ai->a", out - xi, nrm) / l**2)[inner].max()
        assert abs(amp - kept * np.sin(np.abs(phase[inner])).max()) < 2 * sag / l, (period, amp)
        assert np.abs(b.T @ out - b.T @ xz).max() <= content_roundoff(b, xz)
        np.testing.assert_array_equal(out[pinned], xz[pinned])


def test_smoothing_leaves_the_line_elements_next_to_another_burgers_vector_or_glide_plane():
    """``measure.smooth_line_elements`` exchanges nothing where lines of another Burgers vector
    are within its reach (a junction: there it raised the stencil defect of
    examples/bcc_grain_line_free_junction.toml 1e3-fold) nor across a change of glide plane
    (a cross-slipped screw part, where the exchange would turn a line element out of its
    plane): a zigzag on a circle is left there bit for bit, removed elsewhere, and b = -b
    (one line of opposite sense) does not count as another Burgers vector."""
    from monge.core.lines import circular_loop
    from monge.solvers.dislocations import measure as ms

    R, n = 10.0, 180
    x, b, xi = circular_loop([0, 0, 0], [0, 0, 1], R, [1.0, 0, 0], n)
    l = 2 * R * math.sin(math.pi / n)
    nrm = np.cross([0, 0, 1.0], xi)
    phase = math.radians(12) * np.cos(np.pi * np.arange(n))  # period two
    xz = np.cos(phase)[:, None] * xi + np.sin(phase)[:, None] * nrm
    pinned = np.zeros(n, bool)
    reach = 2.5 * l
    # a short line of another Burgers vector just outside the circle at angle 0
    xo = np.array([[R + 0.5 * l, 0.0, 0.0], [R + 0.5 * l, 0.8 * l, 0.0]])
    xio = np.array([[0.0, l, 0], [0.0, l, 0]])
    for bo, left in ((np.array([[0, 1.0, 0]] * 2), True), (-b[:2], False)):
        X, B, XI = np.vstack([x, xo]), np.vstack([b, bo]), np.vstack([xz, xio])
        P = np.concatenate([pinned, [True, True]])
        out = ms.smooth_line_elements(X, B, XI, P, reach, 1.0)
        near = np.linalg.norm(x - xo[0], axis=1) < reach + 2 * l
        moved = np.linalg.norm(out[:n] - xz, axis=1) > 0
        if left:
            assert not moved[np.linalg.norm(x - xo[0], axis=1) < reach].any()
        assert moved[~near].all()  # the zigzag goes everywhere else
        if not left:
            assert moved.all()
    # glide planes that change between monopoles 90 and 91 and between 179 and 0: every
    # exchange stays among monopoles of one plane, so each plane keeps its own content
    normals = np.tile([0, 0, 1.0], (n, 1))
    normals[91:] = [0, 1.0, 0]
    one = slice(0, 91)
    for nr, kept in ((normals, True), (None, False)):
        out = ms.smooth_line_elements(x, b, xz, pinned, reach, 1.0, nr)
        change = np.abs(out[one].sum(axis=0) - xz[one].sum(axis=0)).max()
        assert (change <= content_roundoff(b, xz)) == kept, change
        assert np.linalg.norm(out[40] - xz[40]) > 0.1 * l  # smoothed inside each plane


def test_the_monopoles_own_drag_has_the_exact_gradient():
    """``kinetics.DRAG = "consistent"`` (docs/dislocations.md "Pinned lines"): the drag
    eps |z|^2 / 2 + sum_a B |xi_a| |(N u)_a|^2 / (2 dt) in the scaled glide coordinates, its
    gradient handed to the minimiser against central differences (a smooth function: error
    O(step^2) ~ 1e-10 of the gradient), and for eps = 1 and N = 0 the lumped functional."""
    import scipy.sparse as sp

    from monge.solvers.dislocations.kinetics import _scaled_functional

    rng = np.random.default_rng(3)
    n, m = 7, 11
    P = rng.normal(size=(n, 3, 1))
    P /= np.linalg.norm(P, axis=1)[:, None, :]
    sq = rng.uniform(0.5, 2.0, (n, 1))
    N = sp.csr_matrix(rng.uniform(0, 1, (m, n)) * (rng.uniform(0, 1, (m, n)) < 0.4))
    bl = rng.uniform(0.2, 1.0, m)
    A = rng.normal(size=(3 * n, 3 * n))
    A = A @ A.T / (3 * n)

    def force_terms(u):  # a smooth stand-in for the energy, dE/du exact
        f = u.ravel()
        return 0.5 * float(f @ A @ f) + float(np.sum(np.sin(f))), (A @ f + np.cos(f)).reshape(n, 3)

    fun, _ = _scaled_functional(force_terms, P, sq, 1.7, 1, (N, bl, 0.1))
    v = rng.normal(size=n)
    f0, g = fun(v)
    step = 1e-5
    fd = np.array([(fun(v + step * e)[0] - fun(v - step * e)[0]) / (2 * step) for e in np.eye(n)])
    np.testing.assert_allclose(g, fd, rtol=0, atol=1e-8 * np.abs(g).max())
    lumped, _ = _scaled_functional(force_terms, P, sq, 1.7, 1)
    same, _ = _scaled_functional(force_terms, P, sq, 1.7, 1, (sp.csr_matrix((m, n)), bl, 1.0))
    np.testing.assert_allclose(same(v)[0], lumped(v)[0], rtol=1e-14)
    np.testing.assert_allclose(same(v)[1], lumped(v)[1], rtol=0, atol=1e-14)


# ---------------------------------------------------------------------------------------------
# the pinned corner of the source (docs/dislocations.md "Pinned lines", "the pinned corner")
# ---------------------------------------------------------------------------------------------
L_SRC = SOURCE_LENGTH


def source_case(monopoles=53):
    """The source of the line-free Frank-Read runs: L = 40 a, screw (b along the segment), on
    z = 0 at 1.4 tau_HL, arms along the normal as long as the source."""
    return frank_read_source_case(1.4, "line-free", monopoles)


def _segment(p, q, spacing):
    n = max(1, int(round(np.linalg.norm(q - p) / spacing)))
    s = (np.arange(n) + 0.5) / n
    return p + s[:, None] * (q - p), np.tile((q - p) / n, (n, 1))


def arc_source(h, spacing):
    """The circular arc of sagitta h through the pins (0, -+L/2, 0) (past the semicircle, the
    larger arc), closed by the default arms along +z and the return side at z = L, cut into
    monopoles of about ``spacing``: (points of the arc, x, xi, b)."""
    rad = (L_SRC**2 / 4 + h * h) / (2 * h)
    half = math.asin(L_SRC / (2 * rad))
    if h > L_SRC / 2:
        half = math.pi - half
    th = np.linspace(-half, half, int(round(2 * half * rad / spacing)) + 1)
    pts = np.stack([h - rad + rad * np.cos(th), rad * np.sin(th), 0 * th], axis=1)
    xf, xif = 0.5 * (pts[1:] + pts[:-1]), pts[1:] - pts[:-1]
    a, c, up = pts[0], pts[-1], np.array([0.0, 0.0, L_SRC])
    parts = [_segment(c, c + up, spacing), _segment(c + up, a + up, spacing),
             _segment(a + up, a, spacing)]
    x = np.vstack([xf] + [p[0] for p in parts])
    xi = np.vstack([xif] + [p[1] for p in parts])
    return xf, x, xi, np.tile([0.0, 1.0, 0.0], (x.shape[0], 1))


def test_the_arm_holds_the_line_back_at_its_pin_before_the_semicircle_and_drives_it_past():
    """The arm of a source (b = e_y in the glide plane z = 0, the arm along z ending at the pin
    A) has near its end a resolved shear sigma_yz on the plane that is odd about the pin in
    both in-plane directions (the arm is symmetric under the reflections x -> -x, which
    reverses it, and y -> y_A - (y - y_A), which keeps it; sigma_yz ~ sin 2 phi): it has the
    sign opposite to the driving stress on the source's side (x > 0, y > y_A), holding back the
    line that leaves the pin there before the semicircle, and the sign of the driving stress
    once the line has turned past the glide direction (x > 0, y < y_A).  Its size at 1.5 a is
    a sizeable part of the applied stress (measured 0.019 against 0.034)."""
    import monge.solvers.dislocations as dd
    from monge.case import load_case
    from monge.solvers.dislocations.elasticity import stress_at

    case, tau = source_case()
    _, st = dd.init(load_case(case))
    A = np.array([0.0, -0.5 * L_SRC, 0.0])
    arm = (st.pinned & (np.abs(st.x[:, 0]) < 1e-12) & (np.abs(st.x[:, 1] - A[1]) < 1e-12)
           & (st.x[:, 2] > 0))
    assert arm.sum() > 20 and np.allclose(st.xi[arm] / np.linalg.norm(st.xi[arm], axis=1)[:, None],
                                          [0, 0, -1.0])
    phi = np.radians([45.0, -45.0, 135.0, -135.0])
    pts = A + 1.5 * np.stack([np.cos(phi), np.sin(phi), 0 * phi], axis=1)
    s = stress_at(pts, st.x[arm], st.b[arm], st.xi[arm], 1.0, 0.3, 1.0)[:, 1, 2]
    scale = float(np.abs(s).max())
    np.testing.assert_allclose(s, s[0] * np.array([1, -1, -1, 1]), rtol=0, atol=1e-12 * scale)
    driving = -tau  # sigma_yz of the applied stress
    assert s[0] * driving < 0 and s[1] * driving > 0  # holds back ahead, drives past
    assert abs(s[0]) > 0.3 * tau


def test_past_the_semicircle_the_line_next_to_a_pin_has_no_back_stress():
    """The back-stress sigma_yz (of the whole closed source: the arc and its pinned arms) on a
    circular arc through the pins.  Before the semicircle (sagitta h = 0.36 L, the line leaves
    the pin at +19 degrees from the glide direction) the arm's holding back makes up for the
    missing line beyond the pin: 1-3 a from the pin the back-stress is within 25 % of that in
    the middle of the arc (measured 0.87).  Past it (h = 0.8 L, -26 degrees) the arm drives and
    the first 3 a carry almost none (measured below 0.25 of the middle), so they are driven
    about three times as hard as the arc and curl up next to the pin, as the runs do
    (docs/dislocations.md "the pinned corner").  Both are properties of the model, not of its
    quadrature: halving the monopole spacing (0.34 a -> 0.17 a) moves the field at the same
    points by under 5 % of the middle's (the midpoint rule of a smooth kernel of core a,
    O((spacing/a)^2))."""
    from monge.solvers.dislocations.elasticity import stress_at

    probe_s = np.array([1.0, 1.5, 2.0, 2.5, 3.0])
    for h, ratio in ((0.36 * L_SRC, (0.75, None)), (0.8 * L_SRC, (None, 0.33))):
        fields = []
        for spacing in (0.34, 0.17):
            xf, x, xi, b = arc_source(h, spacing)
            if not fields:  # the probes: points of the coarse arc, kept for the fine one
                s_arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xf, axis=0),
                                                                       axis=1))])
                probes = np.vstack([xf[np.searchsorted(s_arc, probe_s)], xf[len(xf) // 2]])
            fields.append(stress_at(probes, x, b, xi, 1.0, 0.3, 1.0)[:, 1, 2])
        coarse, fine = fields
        mid = fine[-1]
        assert mid > 0  # the arc's own line tension holds it back
        assert np.abs(coarse - fine).max() < 0.05 * mid
        near = fine[:-1] / mid
        if ratio[0] is not None:
            assert near.min() > ratio[0], near
        if ratio[1] is not None:
            assert near.max() < ratio[1], near


@pytest.mark.parametrize(("arms", "pin_elements"), [("lean", True), ("split", True),
                                                    ("normal", False)])
def test_the_other_corners_of_a_source_keep_it_a_closed_current(monkeypatch, arms,
                                                                pin_elements):
    """The measured alternatives to the default corner (monge.solvers.dislocations.loops.ARMS:
    arms leaning over the source, or two arms of b/2 tilted towards and against the glide
    direction; PIN_ELEMENTS = False: the free line ends on the arms) close the source: its
    content sum b (x) xi is zero to the round-off of the sum, the weak closedness residual is at
    round-off, and two steps keep the content."""
    import monge.solvers.dislocations as dd
    import monge.solvers.dislocations.loops as lp
    from monge.case import load_case

    monkeypatch.setattr(lp, "ARMS", arms)
    monkeypatch.setattr(lp, "PIN_ELEMENTS", pin_elements)
    case, _ = source_case(monopoles=41)
    model, st = dd.init(load_case(case))
    assert np.abs(st.b.T @ st.xi).max() < 4 * content_roundoff(st.b, st.xi)
    assert len({tuple(v) for v in st.b}) == (2 if arms == "split" else 1)
    short = st.pinned & (np.linalg.norm(st.xi, axis=1) < 0.3)  # min_spacing
    assert short.sum() == (2 if pin_elements else 0)
    for _ in range(2):
        st = dd.step(model, st, 20.0)
        d = dd.diagnostics(model, st)
        assert d["burgers_content_drift"] < 1e-13 * d["line_length"]
        assert d["closedness_residual"] < 1e-13


# ---------------------------------------------------------------------------------------------
# the dynamic activation stress by the apex (docs/dislocations.md "Activation stress against
# the line-based scheme"; benchmarks/bench_frank_read_activation.py)
# ---------------------------------------------------------------------------------------------
@pytest.mark.slow  # about 5-10 s on two shared cores (36 steps)
def test_line_free_source_is_activated_at_1_4_tau_hl_by_its_apex_without_outrunning_free_glide():
    """One side of the line-free bracket of the dynamic activation stress (issue 18): at
    1.4 tau_HL, dt = min(60, 0.8 a / v_max), the apex of the source (the free monopole farthest
    from the pin segment) passes h = 0.6 L with its speed rising (activated: past the critical
    semicircle and any stable sagitta), so tau_c <= 1.4 tau_HL on this scheme at 0.68 a.  At
    no step does the apex glide faster than a free straight dislocation under tau, M tau b:
    its own convex line and the pinned sides (sigma_yz 0.09-0.17 tau_HL against tau at the
    apex) hold it back; the runs below 1.2 tau_HL end in runaways of the apex at 1.6-3.4
    M tau b, where pieces torn off next to the pins are removed (measured in the benchmark;
    here nothing is removed).  Measured: 36 steps, h = 0.609 L, apex speed 0.36 M tau b
    rising from 0.28 at h = 0.40 L (the bottleneck), at most 0.965 M tau b (the first step,
    the straight line held back only by the pinned sides)."""
    import monge.solvers.dislocations as dd
    from monge.case import load_case
    from monge.verification.dislocations import source_apex

    case, tau = source_case()
    model, st = dd.init(load_case(case))
    mtaub = tau / SOURCE_MATERIAL["drag"]  # b = 1
    vmax, v_prev, speeds, h = tau, math.inf, [], 0.0
    for _ in range(50):
        st = dd.step(model, st, min(60.0, 0.8 / vmax))
        vmax = float(np.max(np.linalg.norm(st.velocity[~st.pinned], axis=1)))
        h, v = source_apex(st.x, st.velocity, st.pinned,
                           ((0, -0.5 * L_SRC, 0), (0, 0.5 * L_SRC, 0)))
        speeds.append(v / mtaub)
        assert v < mtaub, speeds
        if h >= 0.6 * L_SRC and v > v_prev:
            break
        v_prev = v
    assert h >= 0.6 * L_SRC and v > v_prev  # activated
    assert min(speeds) < 0.5 * speeds[0]  # through a bottleneck, not a free glide
    d = dd.diagnostics(model, st)
    assert d["removed"] == 0
    assert d["burgers_content_drift"] < 1e-13 * d["line_length"]
    assert d["closedness_residual"] < 1e-13


@pytest.mark.long  # about 8.5 min of one core (600 steps)
def test_the_line_free_source_emits_its_first_loop():
    """examples/frank_read_emission_line_free.toml to t = 2 400: the source bows
    out, wraps round its pins, its arms annihilate behind them, and a closed loop pinches off
    while the source re-forms between its pins (docs/dislocations.md "Emission on the
    line-free scheme").  Independent of the line order, on the measure's clusters (monopoles
    of one Burgers vector within 1.5 max_spacing of each other): at the end one cluster holds
    the pins, with its free monopoles within L of the chord through them (the re-formed
    source), and a pinless one encloses it (the loop, its slipped area beyond that of a circle
    of 2 L).  Every step: the content within the gamma_n bound per step, the weak closedness
    at round-off, no content removed."""
    import monge.solvers.dislocations as dd
    from monge.case import load_case
    from monge.solvers.dislocations import measure as ms

    case = load_case("examples/frank_read_emission_line_free.toml", ["time.end=2400"])
    L = case.loops[0].length
    model, st = dd.init(case)
    while st.t < case.time.end - 1e-9:
        st = dd.step(model, st, case.time.dt)
        d = dd.diagnostics(model, st)
        assert d["burgers_content_drift"] <= (st.step + 1) * content_roundoff(st.b, st.xi)
        assert d["closedness_residual"] < 1e-12 and d["removed_content"] == 0.0
    assert st.totals.annihilations > 0
    lab = ms.clusters(st.x, st.b, 1.5 * case.transport.max_spacing)
    held = np.unique(lab[st.pinned])
    assert held.size == 1  # both pins and the arms: one line
    source = (lab == held[0]) & ~st.pinned
    chord = np.abs(st.x[source, 0])  # the pins at (0, -+L/2, 0): the chord is x = 0 on z = 0
    assert source.any() and chord.max() < L and np.abs(st.x[source, 1]).max() < 0.5 * L + 1.0
    loops = [k for k in np.unique(lab) if k != held[0]]
    areas = [0.5 * abs(np.cross(st.x[lab == k], st.xi[lab == k]).sum(axis=0)[2]) for k in loops]
    assert max(areas) > math.pi * (2 * L) ** 2
