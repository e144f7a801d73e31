"""The tree codes (fast multipole methods) of monge.solvers.dislocations.farfield (Cartesian
Taylor expansions of the core kernel) and .farfield_laplace (the kernel split into harmonic
potentials beyond a gap, solid harmonics) against the direct pair sum of the non-singular
kernel (docs/theory.md §6.5).

The reference is the exact O(M^2) sum (itself checked against closed forms and a numpy
transcription in test_dislocation_energy.py / test_pair_kernels.py).  The tree's error is the
truncation of Cartesian Taylor expansions of order P at opening angle theta, which falls like
theta^P: the tests check the error bound of the default tolerance (1e-6 rms, issue 18), that
the error falls as the tolerance does, and that the tree is exact to round-off where every pair
is near.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import monge.solvers.dislocations.elasticity as de
import monge.solvers.dislocations.farfield as ff
import monge.solvers.dislocations.farfield_laplace as fl
from monge.core.lines import circular_loop

MU, NU, A = 1.0, 0.3, 1.0
P = de.ElasticParams(MU, NU, A)


def loop_cloud(m, seed=0, density=1e4 / 200.0**3):
    """About m monopoles on closed circular loops (spacing a, 50-400 monopoles each, random
    normals and Burgers vectors) with centres uniform in a box of m / density volume."""
    rng = np.random.default_rng(seed)
    side = (m / density) ** (1 / 3)
    xs, bs, ts = [], [], []
    count = 0
    while count < m:
        n = max(3, int(min(m - count, rng.integers(50, 400))))
        x, b, xi = circular_loop(rng.uniform(-side / 2, side / 2, 3), rng.normal(size=3),
                                 n / (2 * np.pi), rng.normal(size=3), n)
        xs.append(x)
        bs.append(b)
        ts.append(xi)
        count += n
    return np.vstack(xs), np.vstack(bs), np.vstack(ts)


def rms(d, ref):
    """rms of the error vectors relative to the rms of the reference vectors."""
    return float(np.sqrt(np.mean(np.sum(d**2, axis=-1)) / np.mean(np.sum(ref**2, axis=-1))))


@pytest.fixture(scope="module")
def cloud():
    # 1e4 monopoles on ~50 loops in a 300 a box: about half of the pairs are far
    x, b, xi = loop_cloud(10_000, seed=1, density=1e4 / 300.0**3)
    e, gx, gxi = de.energy_and_gradients(x, b, xi, MU, NU, A)
    return x, b, xi, e, gx, gxi


@pytest.fixture(scope="module")
def tree(cloud):
    x, b, xi, *_ = cloud
    stats = {}
    res = ff.fmm_energy_and_gradients(x, b, xi, P.c1, P.c2, A, ff.parameters(1e-6), stats)
    return res, stats


def test_default_tolerance_meets_1e6_rms(cloud, tree):
    x, b, xi, e0, gx0, gxi0 = cloud
    (e, gx, gxi), stats = tree
    # the far field is really used: cells interact by expansions, many pairs are not summed
    assert stats["m2l"] > 1000
    assert stats["near_pairs"] < 0.7 * x.shape[0] ** 2
    assert rms(gx - gx0, gx0) < 1e-6
    assert rms(gxi - gxi0, gxi0) < 1e-6
    assert abs(e - e0) < 1e-6 * abs(e0)


def test_scaled_translation_and_memory(cloud, tree):
    # the M2L runs on scaled expansions (M / alpha!, beta! L, kernel derivatives g! a_g): the
    # factorials of the multi-indices in the graded order of the tables, and the expansions'
    # memory is what the benchmark reports (two arrays of nodes x n_p x 12 doubles)
    n_p = ff._tables(9)[0]
    qf = ff._factorials(9)
    assert qf.shape == (n_p,) and qf[0] == 1.0 and qf[-1] == math.factorial(9)
    assert qf[4] == 2.0 and qf[5] == 1.0  # (2, 0, 0) and (1, 1, 0)
    (_, _, _), stats = tree
    assert stats["expansion_bytes"] == 2 * stats["nodes"] * n_p * 12 * 8
    assert stats["cpu_far"] > 0.0 and stats["cpu_near"] > 0.0


def test_keywords_select_the_tree(cloud, tree):
    x, b, xi, e0, gx0, gxi0 = cloud
    (e1, gx1, gxi1), _ = tree
    e, gx, gxi = de.energy_and_gradients(x, b, xi, MU, NU, A, far_field="tree", tolerance=1e-6)
    assert e == e1
    np.testing.assert_array_equal(gx, gx1)
    np.testing.assert_array_equal(gxi, gxi1)
    e, gx, _ = de.energy_and_gradients(x, b, xi, MU, NU, A, far_field="auto")  # 1e4: direct
    assert e == e0
    np.testing.assert_array_equal(gx, gx0)
    n = 3000
    assert de.energy(x[:n], b[:n], xi[:n], MU, NU, A, far_field="tree") == pytest.approx(
        de.energy(x[:n], b[:n], xi[:n], MU, NU, A), rel=1e-6)
    sig = [0, 0, 0, 1e-3, 0, 0]
    f0 = de.peach_koehler_force(x, b, xi, MU, NU, A, sig)
    f = de.peach_koehler_force(x, b, xi, MU, NU, A, sig, far_field="tree")
    assert rms(f - f0, f0) < 1e-6


def test_error_falls_with_the_tolerance(cloud, tree):
    x, b, xi, e0, gx0, gxi0 = cloud
    errs = []
    for tol in (1e-2, 1e-4):
        _, gx, gxi = de.energy_and_gradients(x, b, xi, MU, NU, A, far_field="tree",
                                             tolerance=tol)
        err = max(rms(gx - gx0, gx0), rms(gxi - gxi0, gxi0))
        assert err < tol
        errs.append(err)
    (_, gx, gxi), _ = tree
    errs.append(max(rms(gx - gx0, gx0), rms(gxi - gxi0, gxi0)))
    assert errs[0] > errs[1] > errs[2]
    # at fixed theta = 0.3 the error falls geometrically with the order, ~theta per order
    by_order = []
    for order in (3, 6):
        _, gx, _ = ff.fmm_energy_and_gradients(x, b, xi, P.c1, P.c2, A,
                                               ff.FMMParams(order, 0.3, 128, 2048))
        by_order.append(rms(gx - gx0, gx0))
    assert by_order[0] > 0.3 ** -2 * by_order[1]


def test_stress_at_other_points(cloud):
    x, b, xi, *_ = cloud
    pts = np.random.default_rng(4).uniform(-80, 80, (300, 3))
    s0 = de.stress_at(pts, x, b, xi, MU, NU, A)
    s = ff.fmm_stress(pts, x, b, xi, P.c1, P.c2, A, ff.parameters(1e-6))
    assert rms((s - s0).reshape(-1, 9), s0.reshape(-1, 9)) < 1e-6
    np.testing.assert_array_equal(s, np.swapaxes(s, 1, 2))


def test_exact_when_every_pair_is_near():
    # one leaf: no expansion is used, the tree is the direct sum up to summation order
    x, b, xi = circular_loop([0, 0, 0], [0.3, 0, 1], 12.0, [1.0, 0.5, 0], 100)
    e0, gx0, gxi0 = de.energy_and_gradients(x, b, xi, MU, NU, A)
    stats = {}
    e, gx, gxi = ff.fmm_energy_and_gradients(x, b, xi, P.c1, P.c2, A, ff.parameters(1e-6), stats)
    assert stats["m2l"] == 0
    assert e == pytest.approx(e0, rel=1e-13)
    np.testing.assert_allclose(gx, gx0, rtol=0, atol=1e-13 * np.abs(gx0).max())
    np.testing.assert_allclose(gxi, gxi0, rtol=0, atol=1e-13 * np.abs(gxi0).max())


def test_taylor_coefficients_of_the_core_kernel():
    # the recurrence for d^k R_a / k! against central differences of R_a itself
    order = 4
    n_p, deg, m1, m2, *_ = ff._tables(order)
    n_top = deg.shape[0]
    r, a2 = np.array([1.3, -0.4, 2.1]), 0.49
    tay = np.empty(n_top)
    ff._taylor_ra(*r, a2, deg, m1, m2, n_top, tay)
    f = lambda v: np.sqrt(v @ v + a2)  # noqa: E731
    h = 1e-4
    ex, ey = np.eye(3)[0], np.eye(3)[1]
    # index 0: R_a; 1..3: gradient; the |k| = 2 entries (2,0,0) and (1,1,0) come next
    assert tay[0] == pytest.approx(f(r), rel=1e-15)
    np.testing.assert_allclose(tay[1:4], r / f(r), rtol=1e-14)
    d2xx = (f(r + h * ex) - 2 * f(r) + f(r - h * ex)) / h**2
    d2xy = (f(r + h * ex + h * ey) - f(r + h * ex - h * ey) - f(r - h * ex + h * ey)
            + f(r - h * ex - h * ey)) / (4 * h * h)
    assert tay[4] == pytest.approx(d2xx / 2, rel=1e-6)
    assert tay[5] == pytest.approx(d2xy, rel=1e-6)


def test_bad_keywords_name_the_key():
    x, b, xi = circular_loop([0, 0, 0], [0, 0, 1], 5.0, [1.0, 0, 0], 16)
    with pytest.raises(ValueError, match="far_field"):
        de.energy(x, b, xi, MU, NU, A, far_field="fmm")
    for tol in (0.0, 1.0, -1e-3, 2.0):
        with pytest.raises(ValueError, match="tolerance"):
            de.energy_and_gradients(x, b, xi, MU, NU, A, far_field="tree", tolerance=tol)


# ---------------------------------------------------------------------------------------------
# the split far field (farfield_laplace): solid harmonics, the split kernel, the gap
# ---------------------------------------------------------------------------------------------
def _full(arr, p):
    """Stored (m >= 0) harmonics spread to all m: X_{n,-m} = (-1)^m conj(X_nm)."""
    return {(n, m): complex(fl._get(arr, n, m)) for n in range(p + 1) for m in range(-n, n + 1)}


def _reg(v, p):
    out = np.empty((p + 1) * (p + 2) // 2, np.complex128)
    fl._regular(*np.asarray(v, float), p, out)
    return _full(out, p)


def _irr(v, p):
    out = np.empty((p + 1) ** 2, np.complex128)
    fl._irregular_full(*np.asarray(v, float), p, np.empty((p + 1) * (p + 2) // 2, np.complex128),
                       out)
    return {(n, m): out[n * n + n + m] for n in range(p + 1) for m in range(-n, n + 1)}


def test_solid_harmonic_expansion_and_translations():
    # the three identities the M2M, M2L and L2L rest on (Helgaker et al. 2000, sec. 9.13);
    # the truncated series converge like (|y| / |x|)^(p+1), here 0.19^31 ~ 1e-22
    x, y = np.array([3.0, 1.0, -2.0]), np.array([0.4, -0.3, 0.5])
    p = 30
    R, I = _reg(y, p), _irr(x, p)
    s = sum(R[k].conjugate() * I[k] for k in R)
    assert s.real == pytest.approx(1.0 / np.linalg.norm(x - y), rel=1e-14)
    assert abs(s.imag) < 1e-15
    a, b = np.array([0.3, -0.7, 0.2]), np.array([-0.5, 0.1, 0.9])
    Ra, Rb, Rab = _reg(a, 6), _reg(b, 6), _reg(a + b, 6)
    for n, m in ((5, 2), (6, -3), (4, 0)):
        v = sum(Ra[j, k] * Rb.get((n - j, m - k), 0.0) for j in range(n + 1)
                for k in range(-j, j + 1))
        assert abs(v - Rab[n, m]) < 1e-14 * max(1.0, abs(Rab[n, m]))
    d, t = np.array([2.0, -3.0, 1.5]), np.array([0.2, 0.25, -0.1])  # |t| / |d| = 0.09
    Rt, Id, Idt = _reg(t, 20), _irr(d, 28), _irr(d + t, 6)  # terms to 0.087^21 ~ 5e-23
    for n, m in ((3, -2), (6, 5), (0, 0)):
        v = sum((-1) ** j * Rt[j, k].conjugate() * Id[n + j, m + k] for j in range(21)
                for k in range(-j, j + 1) if abs(m + k) <= n + j)
        assert abs(v - Idt[n, m]) < 1e-12 * abs(Idt[n, m])


def test_derivatives_of_a_local_expansion():
    # d/dx_i of phi = sum_jk L_jk conj(R_jk(t)) (a real potential: L_{j,-k} = (-1)^k conj L_jk)
    # is again a local expansion; against central differences of phi itself
    p = 6
    rng = np.random.default_rng(3)
    nh = (p + 1) * (p + 2) // 2
    L = rng.normal(size=nh) + 1j * rng.normal(size=nh)
    for j in range(p + 1):
        L[j * (j + 1) // 2] = L[j * (j + 1) // 2].real  # k = 0 is real

    def phi(coef, t, deg):
        R = np.empty(nh, np.complex128)
        fl._regular(*t, deg, R)
        return sum((1.0 if k == 0 else 2.0) * (coef[j * (j + 1) // 2 + k] * R[j * (j + 1) // 2 + k]
                                              .conjugate()).real
                   for j in range(deg + 1) for k in range(j + 1))

    d = np.empty((3, nh), np.complex128)
    fl._derivatives(L, p, d[0], d[1], d[2])
    t, h = np.array([0.3, -0.2, 0.4]), 1e-5
    for i in range(3):
        e = np.eye(3)[i] * h
        fd = (phi(L, t + e, p) - phi(L, t - e, p)) / (2 * h)
        assert phi(d[i], t, p) == pytest.approx(fd, rel=1e-7)


def test_split_kernel_error_beyond_the_gap():
    # lap R_a = 2/R - (3/4) a^4/R^5 + ... and d_k d_l R_a = d_k d_l (R + a^2/(2R)) + O(a^4/R^5):
    # the split form's relative error at the gap g(1e-6) = 25 a is (3/8)(a/g)^4 = 1e-6 for
    # lap R_a, 1.5 (a/g)^4 = 4e-6 for the Hessian (spectral norm against 1/R)
    a, g = 1.0, fl.laplace_parameters(1e-6).gap
    assert (3 / 8) * (a / g) ** 4 == pytest.approx(1e-6, rel=1e-12)
    r = np.array([0.6, -0.48, 0.64]) * g  # |r| = g
    R = np.linalg.norm(r)
    Ra = np.sqrt(R * R + a * a)
    lap = 2 / Ra + a * a / Ra**3
    assert abs(2 / R - lap) / lap == pytest.approx(0.375 * (a / R) ** 4, rel=5 * (a / R) ** 2)
    hess = lambda s: (np.eye(3) - np.outer(r, r) / (R * R + s)) / np.sqrt(R * R + s)  # noqa: E731
    split = (np.eye(3) - np.outer(r, r) / R**2) / R + 0.5 * a * a * (
        3 * np.outer(r, r) / R**5 - np.eye(3) / R**3)
    # the next term of R_a is -a^4 / (8 R^3), whose Hessian has spectral norm 12 / R^5
    err = np.linalg.norm(split - hess(a * a), 2)
    assert 1.0 * a**4 / R**5 < err < 1.5 * a**4 / R**5 * (1 + 2 * (a / R) ** 2)


def test_the_far_field_admits_no_pair_closer_than_the_gap(cloud):
    x, *_ = cloud
    prm = fl.laplace_parameters(1e-6)
    lo = x.min(axis=0)
    size = float((x.max(axis=0) - lo).max()) * (1 + 1e-9)
    codes = ff._morton(x, lo, size)
    o = np.argsort(codes, kind="stable")
    start, end, _, child0, nchild, centre, radius = ff._build_tree(
        codes[o], np.ascontiguousarray(x[o]), lo, size, prm.leaf_size)
    m2l, p2p = ff._walk(start, end, child0, nchild, centre, radius, prm.theta, prm.direct_pairs,
                        prm.gap * A)
    assert m2l.shape[0] > 100
    dist = np.linalg.norm(centre[m2l[:, 0]] - centre[m2l[:, 1]], axis=1)
    assert np.all(dist - radius[m2l[:, 0]] - radius[m2l[:, 1]] > prm.gap * A)
    # and every ordered pair of monopoles is covered once: by an M2L of ancestors or a leaf pair
    cnt = lambda c: end[c] - start[c]  # noqa: E731
    assert int(np.sum(cnt(m2l[:, 0]) * cnt(m2l[:, 1]))
               + np.sum(cnt(p2p[:, 0]) * cnt(p2p[:, 1]))) == x.shape[0] ** 2


@pytest.fixture(scope="module")
def harmonic(cloud):
    x, b, xi, *_ = cloud
    stats = {}
    res = fl.laplace_energy_and_gradients(x, b, xi, P.c1, P.c2, A, fl.laplace_parameters(1e-6),
                                          stats)
    return res, stats


def test_harmonic_far_field_meets_1e6_rms(cloud, harmonic):
    x, b, xi, e0, gx0, gxi0 = cloud
    (e, gx, gxi), stats = harmonic
    assert stats["m2l"] > 500
    assert stats["near_pairs"] < 0.7 * x.shape[0] ** 2
    assert rms(gx - gx0, gx0) < 1e-6
    assert rms(gxi - gxi0, gxi0) < 1e-6
    assert abs(e - e0) < 1e-6 * abs(e0)
    k = fl.HarmonicTreeKernel(1e-6)
    e1, gx1, _ = k.energy_and_gradients(x, b, xi, P)
    assert e1 == e  # the kernel object is the same computation
    np.testing.assert_array_equal(gx1, gx)
    # and the case key selects it (elasticity.select_kernel), through the public functions
    e2, gx2, _ = de.energy_and_gradients(x, b, xi, MU, NU, A, far_field="harmonic",
                                         tolerance=1e-6)
    assert e2 == e
    np.testing.assert_array_equal(gx2, gx)
    sig = [0, 0, 0, 1e-3, 0, 0]
    f0 = de.peach_koehler_force(x, b, xi, MU, NU, A, sig)
    f = de.peach_koehler_force(x, b, xi, MU, NU, A, sig, far_field="harmonic")
    assert rms(f - f0, f0) < 1e-6


def test_harmonic_far_field_in_si_units(cloud):
    # the same cloud in metres (a = 1 nm): the expansions run in units of a, so no term
    # (n - m)! / r^(n+1) overflows; E scales as 1/s, dE/dx as 1/s^2, dE/dxi as 1/s
    x, b, xi, e0, gx0, gxi0 = cloud
    s = 1e-9
    e, gx, gxi = fl.laplace_energy_and_gradients(x * s, b, xi, P.c1, P.c2, A * s,
                                                 fl.laplace_parameters(1e-6))
    assert rms(gx * s**2 - gx0, gx0) < 1e-6
    assert rms(gxi * s - gxi0, gxi0) < 1e-6
    assert abs(e * s - e0) < 1e-6 * abs(e0)


def test_harmonic_error_falls_with_the_tolerance(cloud, harmonic):
    x, b, xi, e0, gx0, gxi0 = cloud
    errs = []
    for tol in (1e-2, 1e-4):
        _, gx, gxi = fl.laplace_energy_and_gradients(x, b, xi, P.c1, P.c2, A,
                                                     fl.laplace_parameters(tol))
        err = max(rms(gx - gx0, gx0), rms(gxi - gxi0, gxi0))
        assert err < tol
        errs.append(err)
    (_, gx, gxi), _ = harmonic
    errs.append(max(rms(gx - gx0, gx0), rms(gxi - gxi0, gxi0)))
    assert errs[0] > errs[1] > errs[2]


def test_harmonic_stress_and_thread_count(cloud):
    import numba

    x, b, xi, *_ = cloud
    pts = np.random.default_rng(4).uniform(-80, 80, (300, 3))
    s0 = de.stress_at(pts, x, b, xi, MU, NU, A)
    k = fl.HarmonicTreeKernel(1e-6)
    s = k.stress_at(pts, x, b, xi, P)
    assert rms((s - s0).reshape(-1, 9), s0.reshape(-1, 9)) < 1e-6
    np.testing.assert_array_equal(s, np.swapaxes(s, 1, 2))
    # every cell's sums are private to one thread, in a fixed order: bitwise the same result on
    # one thread as on all
    n = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        s1 = k.stress_at(pts, x, b, xi, P)
    finally:
        numba.set_num_threads(n)
    np.testing.assert_array_equal(s1, s)


def test_harmonic_exact_when_every_pair_is_near():
    x, b, xi = circular_loop([0, 0, 0], [0.3, 0, 1], 12.0, [1.0, 0.5, 0], 100)
    e0, gx0, gxi0 = de.energy_and_gradients(x, b, xi, MU, NU, A)
    stats = {}
    e, gx, gxi = fl.laplace_energy_and_gradients(x, b, xi, P.c1, P.c2, A,
                                                 fl.laplace_parameters(1e-6), stats)
    assert stats["m2l"] == 0
    assert e == pytest.approx(e0, rel=1e-13)
    np.testing.assert_allclose(gx, gx0, rtol=0, atol=1e-13 * np.abs(gx0).max())
    np.testing.assert_allclose(gxi, gxi0, rtol=0, atol=1e-13 * np.abs(gxi0).max())
    for tol in (0.0, 1.0, -1e-3):
        with pytest.raises(ValueError, match="tolerance"):
            fl.laplace_parameters(tol)


@pytest.mark.parametrize("kernel, tol", [("harmonic", 1e-8), ("tree", 1e-10)])
def test_tolerances_beyond_the_highest_order_close_the_opening_angle(cloud, kernel, tol):
    # below ~1e-7 (harmonic, degree 20) and ~3e-10 (Cartesian tree, order 14) the order can
    # grow no more; the opening angle closes instead.  Before, the order was clipped with the
    # angle kept, and these tolerances were missed (2.1e-8 and 4.3e-10 on this cloud)
    x, b, xi, e0, gx0, gxi0 = cloud
    if kernel == "harmonic":
        prm = fl.laplace_parameters(tol)
        e, gx, gxi = fl.laplace_energy_and_gradients(x, b, xi, P.c1, P.c2, A, prm)
        assert prm.order == 20 and prm.theta < 0.5
    else:
        prm = ff.parameters(tol)
        e, gx, gxi = ff.fmm_energy_and_gradients(x, b, xi, P.c1, P.c2, A, prm)
        assert prm.order == 14 and prm.theta < 0.3
    assert rms(gx - gx0, gx0) < tol
    assert rms(gxi - gxi0, gxi0) < tol
    assert abs(e - e0) < tol * abs(e0)
