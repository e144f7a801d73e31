"""The vectorised LME kernel (issue 19): its exponential against the exactly rounded one, and the
shape functions against an independent dense numpy computation to round-off.

The kernel's sums run in vector lanes (4 on AVX2, 8 on AVX-512) and its exp is a polynomial, so
its results differ from a sequential libm computation by round-off only: the tolerances below are
a few hundred ulps times the conditioning of the 3×3 Newton system, not a machine's figures.
"""

import numba as nb
import numpy as np
import pytest

from monge.core.neighbors import range_search
from monge.core.shape import exp_array, shape_functions, support_radius

EPS = np.finfo(np.float64).eps


def _target_has_fma() -> bool:
    """Whether numba's target (the host, or NUMBA_CPU_NAME / NUMBA_CPU_FEATURES) fuses a
    multiply-add under 'contract', read from the assembly of a function compiled here."""

    @nb.njit(fastmath={"contract"})
    def fused(a, b, c):
        return a * b + c

    fused(1.0, 2.0, 3.0)
    return "fmadd" in fused.inspect_asm(fused.signatures[0])


def _exp_ulp_bound() -> float:
    """The kernels' exp is 1 + r (1 + r T(r)) times 2^k: with FMAs each step rounds once and the
    result lies within 1 ulp. Without them (an x86-64 before Haswell / Zen, or
    NUMBA_CPU_NAME=generic) each multiply-add rounds twice; the extra rounding of r (1 + r T),
    |r (1 + r T)| <= 0.41 against a result >= 0.707, adds at most 0.41 / 0.707 x 0.5 ulp,
    and the inner steps' extra roundings, scaled by r^2 <= 0.12, a few hundredths: 1.5 ulp."""
    return 1.0 if _target_has_fma() else 1.5


def _exact_exp(x):
    """exp in 80-bit long double where the platform has it (x86-64 Linux), else libm's."""
    if np.finfo(np.longdouble).nmant >= 63:
        with np.errstate(over="ignore"):
            return np.exp(x.astype(np.longdouble)), _exp_ulp_bound()
    with np.errstate(over="ignore"):
        # libm itself is within 0.5 ulp of the exact value
        return np.exp(x), _exp_ulp_bound() + 0.5


def test_exp_is_within_one_ulp_of_exact_with_fma_and_1_5_without():
    rng = np.random.default_rng(0)
    x = np.concatenate([np.linspace(-745.0, 709.7, 200_001), rng.uniform(-40.0, 5.0, 200_000),
                        [0.0, -0.0, 1e-300, -1e-300, np.log(2.0) / 2, -np.log(2.0) / 2]])
    got = exp_array(x)
    ref, bound = _exact_exp(x)
    normal = ref >= np.finfo(np.float64).tiny
    ulp = np.abs(got[normal] - ref[normal]) / np.spacing(ref[normal].astype(np.float64))
    assert ulp.max() <= bound
    # Below the normal range the result is subnormal, rounded once (to the subnormal spacing).
    sub = ~normal
    assert np.all(np.abs(got[sub] - ref[sub]) <= np.spacing(0.0))


def test_exp_overflow_underflow_and_nan_as_libm():
    x = np.array([709.79, 710.0, 800.0, 1e300, -746.0, -800.0, -1e300, np.nan, 0.0])
    got = exp_array(x)
    assert np.all(np.isposinf(got[:4]))
    assert np.all(got[4:7] == 0.0)
    assert np.isnan(got[7]) and got[8] == 1.0


def _lattice(dim, n):
    g = np.linspace(0.0, 1.0, n)
    return np.stack(np.meshgrid(*([g] * dim), indexing="ij"), axis=-1).reshape(-1, dim)


def _dense_lme(x, nodes, beta):
    """LME at one point by dense numpy: Newton on log Z with the largest exponent as the shift
    at every step, iterated to the round-off floor; gradients from differentiating r = 0,
    ∇N_a = N_a [−2β_a d_a + 2m + (∇λ)ᵀ(d_a − r)], ∇λ = −J⁻¹(I − 2S + 2 r⊗m)."""
    d = x - nodes
    w = -beta * np.sum(d * d, axis=1)
    lam = np.zeros(len(x))
    best = (np.inf, None)
    for _ in range(60):
        e = w + d @ lam
        p = np.exp(e - e.max())
        p /= p.sum()
        r = p @ d
        J = (d * p[:, None]).T @ d - np.outer(r, r)
        if np.linalg.norm(r) < best[0]:
            best = (np.linalg.norm(r), lam.copy())
        lam = lam - np.linalg.solve(J, r)
    lam = best[1]
    e = w + d @ lam
    p = np.exp(e - e.max())
    p /= p.sum()
    r = p @ d
    J = (d * p[:, None]).T @ d - np.outer(r, r)
    m = (beta * p) @ d
    S = (d * (beta * p)[:, None]).T @ d
    dim = len(x)
    L = -np.linalg.solve(J, np.eye(dim) - 2 * S + 2 * np.outer(r, m))
    G = p[:, None] * (-2 * beta[:, None] * d + 2 * m + (d - r) @ L)
    return p, G, np.linalg.cond(J)


def _check_against_dense(sf, x, nodes, beta_of_point, h):
    """Both computations are iterated to the round-off floor of the residual, |d_a| ε ≈ ε|x|
    (newton_tol = 1e-15): they agree to that floor relative to h, times the condition of J,
    times a few times the number of terms summed (≤ 100 here)."""
    for q in range(len(x)):
        sl = slice(sf.indptr[q], sf.indptr[q + 1])
        idx = sf.indices[sl]
        keep = sf.values[sl] > 0
        N_ref, G_ref, cond = _dense_lme(x[q], nodes[idx[keep]], beta_of_point(q)[idx[keep]])
        tol = 400 * EPS * cond * (1.0 + np.abs(x[q]).max() / h)
        assert np.abs(sf.values[sl][keep] - N_ref).max() <= tol * N_ref.max()
        assert np.abs(sf.gradients[sl][keep] - G_ref).max() <= tol * np.abs(G_ref).max()
        assert np.abs(sf.values[sl][keep] - N_ref).max() <= tol * N_ref.max()
        assert np.abs(sf.gradients[sl][keep] - G_ref).max() <= tol * np.abs(G_ref).max()


@pytest.mark.parametrize("dim, n", [(1, 21), (2, 11), (3, 7)])
def test_values_and_gradients_equal_a_dense_computation_to_round_off(dim, n):
    rng = np.random.default_rng(10 + dim)
    nodes = _lattice(dim, n) + 0.15 / (n - 1) * rng.uniform(-1, 1, (n**dim, dim))
    h = 1.0 / (n - 1)
    x = 0.3 + 0.4 * rng.random((20, dim))
    sf = shape_functions(x, nodes, h=h, newton_tol=1e-15)
    beta = np.full(len(nodes), 1.8 / h**2)
    _check_against_dense(sf, x, nodes, lambda q: beta, h)


def test_nodal_and_point_spacing_equal_a_dense_computation_to_round_off():
    # Nodal β takes the separate pass over β-weighted moments; point_h the β = min(β_a, β_p).
    rng = np.random.default_rng(3)
    nodes = _lattice(3, 8)
    hv = (1.0 + 0.5 * nodes[:, 0]) / 7
    x = 0.3 + 0.4 * rng.random((15, 3))
    ph = np.full(len(x), 1.3 / 7)
    sf = shape_functions(x, nodes, h=hv, point_h=ph, newton_tol=1e-15)
    beta = 1.8 / hv**2
    _check_against_dense(sf, x, nodes, lambda q: np.minimum(beta, 1.8 / ph[q] ** 2), 1 / 7)


def _verlet_cloud(seed, points):
    """A lattice of nodes (h = 1/8), points inside it, and a candidate list one h wider than
    the support radius (a Verlet list's skin): (rng, nodes, h, x, candidates)."""
    rng = np.random.default_rng(seed)
    nodes = _lattice(3, 9)
    h = 1 / 8
    x = 0.25 + 0.5 * rng.random((points, 3))
    return rng, nodes, h, x, range_search(x, nodes, support_radius(h, 1.8, 1e-6) + h)


def test_candidates_beyond_the_support_give_the_same_functions():
    # A Verlet list (candidates outside the support) takes the compacting path of the kernel
    # (kept in the rows with compact=False, dropped after by compacted(); compact=True would cut
    # the rows first, test_verlet_rows_cut_…); a range search at the support radius the in-place
    # one. Same functions to round-off.
    from monge.core.shape import compacted

    _, nodes, h, x, cand = _verlet_cloud(4, 40)
    tight = shape_functions(x, nodes, h=h)
    wide = compacted(shape_functions(x, nodes, h=h, candidates=cand, compact=False))
    assert np.array_equal(np.diff(tight.indptr), np.diff(wide.indptr))
    for q in range(len(x)):
        a = slice(tight.indptr[q], tight.indptr[q + 1])
        b = slice(wide.indptr[q], wide.indptr[q + 1])
        oa, ob = np.argsort(tight.indices[a]), np.argsort(wide.indices[b])
        np.testing.assert_array_equal(tight.indices[a][oa], wide.indices[b][ob])
        np.testing.assert_allclose(wide.values[b][ob], tight.values[a][oa], rtol=0,
                                   atol=1e-13 * tight.values[a].max())
        np.testing.assert_allclose(wide.gradients[b][ob], tight.gradients[a][oa], rtol=0,
                                   atol=1e-13 * np.abs(tight.gradients[a]).max())


def test_compacted_rows_drop_the_candidates_outside_the_support_and_change_no_sum():
    # The Verlet rows (compact=False) hold exact zeros beyond the support; compacted() drops
    # them, and the sums in row order (interpolation, the 2D gradient, scatter, the stress
    # assembly) keep their bits: the terms left out were 0 and the others keep their order.
    # The 3D gradient of three components is a fastmath kernel whose lanes split each row:
    # there only round-off, n_row eps sum_j |f_a (grad N_j)| per sum, may move.
    from monge.core import transport
    from monge.core.shape import compacted

    rng, nodes, h, x, cand = _verlet_cloud(5, 60)
    wide = shape_functions(x, nodes, h=h, candidates=cand, compact=False)
    tight = compacted(wide)
    zeros = wide.values == 0.0
    assert zeros.any() and np.all(wide.gradients[zeros] == 0.0)
    assert tight.nnz == wide.nnz - zeros.sum()
    assert np.all(tight.values > 0.0)
    np.testing.assert_array_equal(np.diff(tight.indptr),
                                  np.add.reduceat(~zeros, wide.indptr[:-1]))
    np.testing.assert_array_equal(tight.indices, wide.indices[~zeros])
    np.testing.assert_array_equal(tight.gradients, wide.gradients[~zeros])
    assert tight.lam is wide.lam and tight.n_nodes == wide.n_nodes
    f = rng.standard_normal((len(nodes), 3))
    w = rng.random(len(x))
    stress = rng.standard_normal((len(x), 3, 3))
    for op in (lambda sf: transport.interpolate(sf, f),
               lambda sf: transport.gradient(sf, f[:, :2]),
               lambda sf: transport.interpolate(sf, rng.standard_normal((len(nodes), 7))),
               lambda sf: transport.scatter(sf, w),
               lambda sf: transport.scatter_stress(sf, stress)):
        state = rng.bit_generator.state
        a = op(wide)
        rng.bit_generator.state = state
        np.testing.assert_array_equal(op(tight), a)
    bound = np.zeros((len(x), 3, 3))
    for q in range(len(x)):
        r = slice(tight.indptr[q], tight.indptr[q + 1])
        terms = np.abs(f[tight.indices[r]])[:, :, None] * np.abs(tight.gradients[r])[:, None]
        bound[q] = (r.stop - r.start) * EPS * terms.sum(axis=0)
    diff = np.abs(transport.gradient(tight, f) - transport.gradient(wide, f))
    assert np.all(diff <= bound)
    # rows with nothing to drop: the same object back
    assert compacted(tight) is tight


def test_verlet_rows_cut_before_the_solves_give_the_compacted_functions():
    # compact=True with a candidate list cuts the rows to the supports first (shape._supports)
    # and solves on those: the same entries in the same order as the functions computed on the
    # full rows and compacted after, and the same values to round-off.
    from monge.core.shape import compacted

    _, nodes, h, x, cand = _verlet_cloud(6, 60)
    full = compacted(shape_functions(x, nodes, h=h, candidates=cand, compact=False))
    cut = shape_functions(x, nodes, h=h, candidates=cand, compact=True)
    assert cut.nnz < cand[1].size
    np.testing.assert_array_equal(cut.indptr, full.indptr)
    np.testing.assert_array_equal(cut.indices, full.indices)
    np.testing.assert_allclose(cut.values, full.values, rtol=0, atol=1e-13)
    np.testing.assert_allclose(cut.gradients, full.gradients, rtol=0,
                               atol=1e-13 * np.abs(full.gradients).max())
    np.testing.assert_array_equal(cut.lam, full.lam)


def test_weights_beyond_the_range_of_exp_are_shifted():
    # γ = 2400 and tol = 1e-320: the two nodes around a midpoint carry prior exponents −600, so
    # Z = 2e^-600 ≈ 5e-261 lies below the unshifted range (1e-250): the kernel must find the
    # largest exponent and shift. The two-node functions are exactly linear interpolation
    # (Σ N = 1 and Σ N d = 0 leave no freedom): 1/2, 1/2 and ∓1/h.
    nodes = np.linspace(0.0, 1.0, 11)[:, None]
    x = np.array([[0.35], [0.65]])
    sf = shape_functions(x, nodes, h=0.1, gamma=2400.0, tol=1e-320, newton_tol=1e-15)
    for q, (lo, hi) in enumerate([(3, 4), (6, 7)]):
        sl = slice(sf.indptr[q], sf.indptr[q + 1])
        order = np.argsort(sf.indices[sl])
        assert sf.indices[sl][order].tolist() == [lo, hi]
        a, b = nodes[lo, 0], nodes[hi, 0]
        t = (x[q, 0] - a) / (b - a)
        # |ΔN| ≤ |r| / (b − a), with |r| at the residual floor 64 ε |x| of the kernel; the
        # exponents ≈ 600 carry a rounding of 600 ε into the weights.
        np.testing.assert_allclose(sf.values[sl][order], [1 - t, t], rtol=0,
                                   atol=64 * EPS * 0.65 / 0.1 + 600 * EPS)
        np.testing.assert_allclose(sf.gradients[sl][order, 0], [-1 / (b - a), 1 / (b - a)],
                                   rtol=2400 * EPS)


def test_the_newton_loop_calls_no_compiled_helper_that_takes_arrays():
    """numba counts references with atomic increments and decrements around every call of a
    compiled helper that takes arrays (one pair per array): ~40 ns per call of a 90 ns moment
    pass, half the Newton kernel's time before its passes were inlined (docs/performance.md
    "Session 17"). The loop compiled here afresh (the cache keeps no assembly) may call only
    the scalar exponential, where LLVM does not inline it."""
    import re

    from monge.core import shape
    from monge.core.arrays import pad_vectors

    opts = {k: v for k, v in shape._lme_points.targetoptions.items()
            if k not in ("cache", "nopython")}
    fresh = nb.njit(cache=False, **opts)(shape._lme_points.py_func)
    rng = np.random.default_rng(1)
    nodes = np.stack(np.meshgrid(*[np.linspace(0, 1, 5)] * 3, indexing="ij"), -1).reshape(-1, 3)
    x = rng.uniform(0.2, 0.8, (8, 3))
    indptr, indices = range_search(x, nodes, 0.6)
    maxrow = int(np.max(np.diff(indptr)))
    values = np.zeros(indices.shape[0])
    grads = np.zeros((indices.shape[0], 3))
    status = np.zeros(8, dtype=np.int64)
    fresh(0, 8, pad_vectors(x), pad_vectors(nodes), np.full(nodes.shape[0], 1.8 / 0.25**2),
          np.full(8, np.inf), indptr, indices, np.log(1e-6), np.zeros((8, 3)), 100, 1e-10,
          values, grads, grads.reshape(-1), status, *shape._scratch.py_func(maxrow))
    assert np.all(status == 0)
    asm = fresh.inspect_asm(fresh.signatures[0]).split("_ZN7cpython")[0]
    # numba's mangled names: _ZN5monge4core5shape<length><name>...
    named = {rest[:int(k)] for k, rest in re.findall(r"_ZN5monge4core5shape(\d+)(\w+)", asm)}
    assert named - {"_lme_points"} <= {"_exp"}
