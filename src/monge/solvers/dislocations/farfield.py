r"""Fast multipole evaluation of the non-singular pair sum: O(M) far field, direct near field.

docs/theory.md §6.5.  Every term of the kernel (eq. 6.5) is a derivative of R_a(r) =
sqrt(r.r + a^2) contracted with data of the two monopoles, so the row sums of target i are
linear in twelve fields of the sources,

    Phi_mn(x) = sum_j lap R_a(x - x_j) xi_jm b_jn     (9),
    Psi_k(x)  = sum_j d_k d_l R_a(x - x_j) e_jl         (3),  e = b x xi,

and their gradients:  e_i = c1 (2 b_im xi_in Phi_mn - s_i Phi_mm) + c2 e_i.Psi,
dE/dxi_i = c1 (2 b_i.Phi - b_i tr Phi) + c2 Psi x b_i,  dE/dx_i = the same with grad Phi,
grad Psi (p = b_i.xi_j, q = b_j.xi_i as in :mod:`.pair_kernels`).

The fields are expanded in Cartesian Taylor series of total order P about the centres of the
cells of an octree (Morton order, leaves of at most ``leaf_size`` monopoles): multipole moments
M_alpha = sum_j q_j (c - x_j)^alpha (P2M, M2M), local coefficients L_beta (M2L, L2L) and their
evaluation with the gradient (L2P), the "Cartesian FMM" of Dehnen (J. Comput. Phys. 179 (2002)
27) with the interaction lists of a dual tree walk.  The Taylor coefficients of R_a itself come
from the recurrence for (r.r + a^2)^s of Duan & Krasny / Lindsay & Krasny (J. Comput. Phys. 172
(2001) 879) with s = 1/2 (derived in the comment of :func:`_taylor_ra`); the expansion is of
the *non-singular* kernel, so no r >> a approximation enters: its radius of convergence is
sqrt(R^2 + a^2) >= R.  Cells A, B interact by M2L when (r_A + r_B) < theta |c_A - c_B|, else
they are opened; leaf-leaf pairs that are not separated are summed directly by the vectorised
row kernel :func:`.pair_kernels.grad_row` over contiguous source ranges.

One key controls the error: ``tolerance`` in (0, 1) sets the expansion order P and the opening
angle theta (:func:`parameters`); the rms force error against the direct sum was measured below
the tolerance on random loop clouds (tests/unit/dislocations/test_farfield.py).
:mod:`.farfield_laplace` reuses this tree and walk for the kernel split into harmonic
potentials (``far_field = "harmonic"``).
"""

from __future__ import annotations

import math
import time
from functools import lru_cache

import numpy as np
from numba import get_num_threads, njit, prange

from monge.solvers.dislocations.pair_kernels import (
    finish_grad,
    grad_row,
    pack_sources,
    pack_targets,
    stress_row,
    target_terms,
)

__all__ = [
    "TREE_THRESHOLD",
    "FMMParams",
    "fmm_energy_and_gradients",
    "fmm_stress",
    "parameters",
]

_JIT = dict(cache=True, fastmath=True, error_model="numpy")
# far_field="auto" takes the harmonic tree above this many monopoles, the direct sum below: the
# measured crossover of both trees with the direct sum, 2.8e4 and 2.9e4 (docs/performance.md,
# "Dislocation far field", sessions 9 and 10)
TREE_THRESHOLD = 30_000
_NSTR = 12  # strengths: xi_m b_n (9), e = b x xi (3)


class FMMParams(tuple):
    """(order P, opening angle theta, leaf size, direct-pair threshold)."""

    __slots__ = ()

    def __new__(cls, order: int, theta: float, leaf_size: int, direct_pairs: int):
        return tuple.__new__(cls, (int(order), float(theta), int(leaf_size), int(direct_pairs)))

    order = property(lambda s: s[0])
    theta = property(lambda s: s[1])
    leaf_size = property(lambda s: s[2])
    direct_pairs = property(lambda s: s[3])


def parameters(tolerance: float) -> FMMParams:
    """Expansion order and opening angle for a relative (rms) force tolerance in (0, 1).

    The truncation error of an order-P expansion at opening angle theta falls like
    theta^(P+1) (Dehnen 2002), and the gradient loses one order.  With theta = 0.3 the order is
    P = ceil(log(tol) / log(theta)) - 3, at least 2 (where it would exceed 14, P = 14 and
    theta = tol^(1/17)); measured on random loop clouds of
    6e3 - 1e5 monopoles (tests/unit/dislocations/test_farfield.py,
    benchmarks/bench_farfield.py) this keeps the rms error of dE/dx below ``tolerance``
    (P = 8 gave 4e-7 - 1e-6 at 1e-6, hence P = 9 there).  Leaves hold at most 128 monopoles,
    and separated cells whose product of counts is below 2048 are summed directly.

    >>> parameters(1e-6).order, parameters(1e-3).order
    (9, 3)
    """
    if not (0.0 < tolerance < 1.0):
        raise ValueError(f"far-field tolerance must lie in (0, 1), got {tolerance!r}")
    # below ~3e-10 the order stays at 14 and the opening angle closes to tol^(1/17) (with
    # theta kept at 0.3 the error stopped falling: 4.3e-10 at 1e-10 on the test cloud)
    order, theta = order_and_angle(tolerance, 0.3, 3, 2, 14)
    return FMMParams(order, theta, 128, 2048)


def order_and_angle(tolerance: float, theta: float, offset: int, lowest: int,
                    highest: int) -> tuple[int, float]:
    """The expansion order P = ceil(log(tol) / log(theta)) - offset (at least ``lowest``) of
    a tree whose error falls like theta^(P + offset); where P would exceed ``highest`` it
    stays there and the opening angle closes instead, to theta = tol^(1/(highest + offset)),
    so that theta^(P + offset) = tol all the same (both trees of this package).

    >>> order_and_angle(1e-6, 0.5, 2, 3, 20)
    (18, 0.5)
    >>> P, th = order_and_angle(1e-8, 0.5, 2, 3, 20); P, round(th, 3)
    (20, 0.433)
    """
    order = max(lowest, math.ceil(math.log(tolerance) / math.log(theta)) - offset)
    if order > highest:
        return highest, tolerance ** (1.0 / (highest + offset))
    return order, theta


# ---------------------------------------------------------------------------------------------
# multi-index tables (graded order: all |k| = 0, then 1, ...)
# ---------------------------------------------------------------------------------------------
@lru_cache(maxsize=16)
def _tables(P: int):
    top = P + 2
    idx = [(i, j, n - i - j) for n in range(top + 1) for i in range(n, -1, -1)
           for j in range(n - i, -1, -1)]
    pos = {k: q for q, k in enumerate(idx)}
    nsz = lambda n: (n + 1) * (n + 2) * (n + 3) // 6  # noqa: E731
    n_p, n_top = nsz(P), nsz(top)
    mi = np.array(idx, dtype=np.int64)
    deg = mi.sum(axis=1)
    e = np.eye(3, dtype=np.int64)
    m1 = -np.ones((n_top, 3), np.int64)
    m2 = -np.ones((n_top, 3), np.int64)
    par = np.zeros((n_top, 2), np.int64)  # monomial parent (index, axis)
    for q, k in enumerate(idx):
        for d in range(3):
            if k[d] >= 1:
                m1[q, d] = pos[tuple(np.array(k) - e[d])]
            if k[d] >= 2:
                m2[q, d] = pos[tuple(np.array(k) - 2 * e[d])]
        if q:
            d = next(d for d in range(3) if k[d])
            par[q] = (m1[q, d], d)
    # kernels of |delta| <= P from the Taylor coefficients of R_a up to P + 2:
    # lap R (3 terms) and d_k d_l R for kl = 00, 11, 22, 12, 02, 01
    kl = ((0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1))
    shift = np.zeros((n_p, 9), np.int64)
    fac = np.zeros((n_p, 9))
    for q in range(n_p):
        k = np.array(idx[q])
        for d in range(3):
            shift[q, d] = pos[tuple(k + 2 * e[d])]
            fac[q, d] = (k[d] + 2) * (k[d] + 1)
        for c, (a, b) in enumerate(kl):
            shift[q, 3 + c] = pos[tuple(k + e[a] + e[b])]
            fac[q, 3 + c] = (k[a] + 2) * (k[a] + 1) if a == b else (k[a] + 1) * (k[b] + 1)
    # pairs (alpha, beta) with |alpha| + |beta| <= P: (a, b, a+b, multinomial (a+b)! / a! b!)
    pa, pb, pg, pc = [], [], [], []
    fact = [math.factorial(n) for n in range(2 * top + 1)]
    for qa in range(n_p):
        for qb in range(n_p):
            if deg[qa] + deg[qb] <= P:
                ka, kb = idx[qa], idx[qb]
                g = tuple(x + y for x, y in zip(ka, kb, strict=True))
                pa.append(qa)
                pb.append(qb)
                pg.append(pos[g])
                pc.append(np.prod([fact[g[d]] / (fact[ka[d]] * fact[kb[d]]) for d in range(3)]))
    # gradient of a local expansion: d_i sum L_beta t^beta = sum (beta_i + 1) L_{beta+e_i} t^beta
    n_g = nsz(P - 1)
    gi = np.zeros((n_g, 3), np.int64)
    gf = np.zeros((n_g, 3))
    for q in range(n_g):
        k = np.array(idx[q])
        for d in range(3):
            gi[q, d] = pos[tuple(k + e[d])]
            gf[q, d] = k[d] + 1
    pa, pb, pg, pc = np.array(pa), np.array(pb), np.array(pg), np.array(pc)
    o = np.lexsort((pa, pb))  # grouped by beta: the M2L keeps one beta's sums in registers
    pa, pb, pg, pc = pa[o], pb[o], pg[o], pc[o]
    boff = np.searchsorted(pb, np.arange(n_p + 1)).astype(np.int64)
    # in each beta's group alpha runs 0, 1, 2, ... (graded order): the M2L relies on it
    assert all(np.array_equal(pa[boff[q]:boff[q + 1]], np.arange(boff[q + 1] - boff[q]))
               for q in range(n_p))
    return (n_p, deg[:n_top].copy(), m1, m2, par, shift, fac, pa, pb, pg, pc, boff, gi, gf)


@lru_cache(maxsize=16)
def _factorials(P: int) -> np.ndarray:
    """alpha! = alpha_x! alpha_y! alpha_z! for |alpha| <= P, in the order of :func:`_tables`."""
    idx = [(i, j, n - i - j) for n in range(P + 1) for i in range(n, -1, -1)
           for j in range(n - i, -1, -1)]
    return np.array([math.factorial(i) * math.factorial(j) * math.factorial(k)
                     for i, j, k in idx], dtype=float)


# ---------------------------------------------------------------------------------------------
# octree in Morton order
# ---------------------------------------------------------------------------------------------
@njit(**_JIT)
def _spread(v):  # pragma: no cover - compiled
    v &= 0x1FFFFF
    v = (v | (v << 32)) & 0x1F00000000FFFF
    v = (v | (v << 16)) & 0x1F0000FF0000FF
    v = (v | (v << 8)) & 0x100F00F00F00F00F
    v = (v | (v << 4)) & 0x10C30C30C30C30C3
    v = (v | (v << 2)) & 0x1249249249249249
    return v


@njit(**_JIT)
def _morton(x, lo, size):  # pragma: no cover - compiled
    m = x.shape[0]
    codes = np.empty(m, np.int64)
    s = (2**21 - 1) / size
    for i in range(m):
        c0 = np.int64((x[i, 0] - lo[0]) * s)
        c1 = np.int64((x[i, 1] - lo[1]) * s)
        c2 = np.int64((x[i, 2] - lo[2]) * s)
        codes[i] = (_spread(c0) << 2) | (_spread(c1) << 1) | _spread(c2)
    return codes


@njit(parallel=True, cache=True)
def strengths(b, xi):  # pragma: no cover - compiled
    """The 12 far-field strengths of each monopole: xi_m b_n (row-major m, n) and e = b x xi
    (one parallel pass; the numpy broadcast and cross took 0.5 s at 1e6 monopoles)."""
    m = b.shape[0]
    q = np.empty((m, 12))
    for i in prange(m):
        for r in range(3):
            for c in range(3):
                q[i, 3 * r + c] = xi[i, r] * b[i, c]
        q[i, 9] = b[i, 1] * xi[i, 2] - b[i, 2] * xi[i, 1]
        q[i, 10] = b[i, 2] * xi[i, 0] - b[i, 0] * xi[i, 2]
        q[i, 11] = b[i, 0] * xi[i, 1] - b[i, 1] * xi[i, 0]
    return q


def unsort(order: np.ndarray, arr: np.ndarray) -> np.ndarray:
    """``out[order] = arr`` (rows back from Morton order) as one parallel pass."""
    out = np.empty_like(arr)
    m = arr.shape[0]
    _scatter_rows(order, np.ascontiguousarray(arr).reshape(m, -1), out.reshape(m, -1))
    return out


@njit(parallel=True, cache=True)
def _scatter_rows(order, src, out):  # pragma: no cover - compiled
    for i in prange(src.shape[0]):
        for k in range(src.shape[1]):
            out[order[i], k] = src[i, k]


@njit(cache=True)
def _build_tree(codes, xs, lo, size, leaf_size):  # pragma: no cover - compiled
    """Nodes of the octree over Morton-sorted codes: breadth first, children contiguous."""
    m = codes.shape[0]
    cap = max(16, 4 * (m // max(1, leaf_size) + 1) * 2)
    start = np.empty(cap, np.int64)
    end = np.empty(cap, np.int64)
    level = np.empty(cap, np.int64)
    child0 = -np.ones(cap, np.int64)
    nchild = np.zeros(cap, np.int64)
    centre = np.empty((cap, 3))
    start[0] = 0
    end[0] = m
    level[0] = 0
    for d in range(3):
        centre[0, d] = lo[d] + 0.5 * size
    n = 1
    q = 0
    while q < n:
        s0 = start[q]
        e0 = end[q]
        lv = level[q]
        if e0 - s0 > leaf_size and lv < 21:
            sh = 3 * (20 - lv)
            half = size / 2.0 ** (lv + 2)
            child0[q] = n
            j = s0
            while j < e0:
                key = (codes[j] >> sh) & 7
                k = j
                while k < e0 and ((codes[k] >> sh) & 7) == key:
                    k += 1
                if n >= cap:  # grow
                    cap2 = 2 * cap
                    start = np.concatenate((start, np.empty(cap, np.int64)))
                    end = np.concatenate((end, np.empty(cap, np.int64)))
                    level = np.concatenate((level, np.empty(cap, np.int64)))
                    child0 = np.concatenate((child0, -np.ones(cap, np.int64)))
                    nchild = np.concatenate((nchild, np.zeros(cap, np.int64)))
                    centre = np.concatenate((centre, np.empty((cap, 3))))
                    cap = cap2
                start[n] = j
                end[n] = k
                level[n] = lv + 1
                centre[n, 0] = centre[q, 0] + (half if key & 4 else -half)
                centre[n, 1] = centre[q, 1] + (half if key & 2 else -half)
                centre[n, 2] = centre[q, 2] + (half if key & 1 else -half)
                n += 1
                nchild[q] += 1
                j = k
        q += 1
    # expansion centre: the centre of the particles' bounding box (tighter than the octant's
    # for line-like clouds, so more cells pass the opening test at the same theta)
    radius = np.zeros(n)
    for q in range(n):
        for d in range(3):
            lo_d = np.inf
            hi_d = -np.inf
            for i in range(start[q], end[q]):
                lo_d = min(lo_d, xs[i, d])
                hi_d = max(hi_d, xs[i, d])
            centre[q, d] = 0.5 * (lo_d + hi_d)
        r2 = 0.0
        for i in range(start[q], end[q]):
            d0 = xs[i, 0] - centre[q, 0]
            d1 = xs[i, 1] - centre[q, 1]
            d2 = xs[i, 2] - centre[q, 2]
            r2 = max(r2, d0 * d0 + d1 * d1 + d2 * d2)
        radius[q] = math.sqrt(r2)
    return (start[:n].copy(), end[:n].copy(), level[:n].copy(), child0[:n].copy(),
            nchild[:n].copy(), centre[:n].copy(), radius)


@njit(cache=True)
def _push(buf, n, a, b):  # pragma: no cover - compiled
    if n >= buf.shape[0]:
        buf = np.concatenate((buf, np.empty_like(buf)))
    buf[n, 0] = a
    buf[n, 1] = b
    return buf


@njit(cache=True)
def _walk(start, end, child0, nchild, centre, radius, theta, direct_pairs,
          min_gap):  # pragma: no cover - compiled
    """Dual tree walk: the M2L pairs (target cell, source cell) and the direct leaf pairs.

    Cells are separated when r_A + r_B < theta |c_A - c_B| and their gap |c_A - c_B| - r_A - r_B
    exceeds ``min_gap`` (0 here; the split kernel of :mod:`.farfield_laplace` needs one)."""
    stack = np.empty((1024, 2), np.int64)
    m2l = np.empty((1024, 2), np.int64)
    p2p = np.empty((1024, 2), np.int64)
    ns = 0
    nm = 0
    npp = 0
    stack = _push(stack, ns, 0, 0)
    ns = 1
    while ns > 0:
        ns -= 1
        A = stack[ns, 0]
        B = stack[ns, 1]
        leafA = nchild[A] == 0
        leafB = nchild[B] == 0
        if A == B:
            if leafA:
                p2p = _push(p2p, npp, A, B)
                npp += 1
            else:
                for a in range(child0[A], child0[A] + nchild[A]):
                    for b in range(child0[A], child0[A] + nchild[A]):
                        stack = _push(stack, ns, a, b)
                        ns += 1
            continue
        d0 = centre[A, 0] - centre[B, 0]
        d1 = centre[A, 1] - centre[B, 1]
        d2 = centre[A, 2] - centre[B, 2]
        dist = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        if radius[A] + radius[B] < theta * dist and dist - radius[A] - radius[B] > min_gap:
            if leafA and (end[A] - start[A]) * (end[B] - start[B]) <= direct_pairs:
                p2p = _push(p2p, npp, A, B)
                npp += 1
            else:
                m2l = _push(m2l, nm, A, B)
                nm += 1
        elif leafA and leafB:
            p2p = _push(p2p, npp, A, B)
            npp += 1
        elif leafB or (not leafA and radius[A] >= radius[B]):
            for a in range(child0[A], child0[A] + nchild[A]):
                stack = _push(stack, ns, a, B)
                ns += 1
        else:
            for b in range(child0[B], child0[B] + nchild[B]):
                stack = _push(stack, ns, A, b)
                ns += 1
    return m2l[:nm].copy(), p2p[:npp].copy()


# ---------------------------------------------------------------------------------------------
# expansions
# ---------------------------------------------------------------------------------------------
@njit(**_JIT)
def _monomials(t0, t1, t2, par, n, out):  # pragma: no cover - compiled
    out[0] = 1.0
    for q in range(1, n):
        d = par[q, 1]
        out[q] = out[par[q, 0]] * (t0 if d == 0 else (t1 if d == 1 else t2))


@njit(**_JIT)
def _taylor_ra(r0, r1, r2, a2, deg, m1, m2, n, out):  # pragma: no cover - compiled
    """Taylor coefficients a_k = d^k R_a / k! at r, |k| <= order, by the recurrence.

    f = u^s with u = r.r + a^2 satisfies u df/dx_i = 2 s x_i f.  Summing h_i times it and taking
    the coefficient of h^k of f(r + h) = sum a_k h^k gives
    u |k| a_k + (2|k| - 2 - 2s) sum_i r_i a_{k-e_i} + (|k| - 2 - 2s) sum_i a_{k-2e_i} = 0,
    here with s = 1/2 (Lindsay & Krasny 2001 give the case s = -1/2).
    """
    u = r0 * r0 + r1 * r1 + r2 * r2 + a2
    out[0] = math.sqrt(u)
    iu = 1.0 / u
    for q in range(1, n):
        k = deg[q]
        s1 = 0.0
        s2 = 0.0
        i = m1[q, 0]
        if i >= 0:
            s1 += r0 * out[i]
        i = m1[q, 1]
        if i >= 0:
            s1 += r1 * out[i]
        i = m1[q, 2]
        if i >= 0:
            s1 += r2 * out[i]
        for d in range(3):
            i = m2[q, d]
            if i >= 0:
                s2 += out[i]
        out[q] = -((2 * k - 3) * s1 + (k - 3) * s2) * iu / k


@njit(parallel=True, **_JIT)
def _p2m(start, end, nchild, centre, xs, q, par, n_p, mom):  # pragma: no cover - compiled
    nn = start.shape[0]
    for c in prange(nn):
        if nchild[c] != 0:
            continue
        mono = np.empty(n_p)
        for j in range(start[c], end[c]):
            _monomials(centre[c, 0] - xs[j, 0], centre[c, 1] - xs[j, 1],
                       centre[c, 2] - xs[j, 2], par, n_p, mono)
            for a in range(n_p):
                ma = mono[a]
                for s in range(_NSTR):
                    mom[c, a, s] += ma * q[j, s]


@njit(parallel=True, **_JIT)
def _m2m(nodes, child0, nchild, centre, par, n_p, pa, pb, pg, pc, mom):  # pragma: no cover
    for t in prange(nodes.shape[0]):
        c = nodes[t]
        w = np.empty(n_p)
        for ch in range(child0[c], child0[c] + nchild[c]):
            _monomials(centre[c, 0] - centre[ch, 0], centre[c, 1] - centre[ch, 1],
                       centre[c, 2] - centre[ch, 2], par, n_p, w)
            for p in range(pa.shape[0]):
                f = pc[p] * w[pb[p]]
                g = pg[p]
                a = pa[p]
                for s in range(_NSTR):
                    mom[c, g, s] += f * mom[ch, a, s]


@njit(parallel=True, **_JIT)
def _m2l(targets, offsets, srcs, centre, radius, a2, theta, order, nsz, deg, m1, m2, shift, fac,
         boff, pg, mom, loc):  # pragma: no cover - compiled
    """L_beta(A) += sum_alpha C(alpha+beta, alpha) a_{alpha+beta}(c_A - c_B) M_alpha(B), scaled.

    With Mt_alpha = M_alpha / alpha!, Lh_beta = beta! L_beta and D_g = g! a_g (the derivative
    itself: ``fac`` carries the g!) this is Lh_beta += sum_alpha D_{alpha+beta} Mt_alpha, with
    no binomial in the loop: 18 multiply-adds per (alpha, beta) instead of 22 operations
    (per M2L 1.14-1.2x faster at 3e4 and 1e5 monopoles, the same error: docs/performance.md).

    A pair at separation ratio rho = (r_A + r_B) / |c_A - c_B| < theta is truncated at the
    order P' with rho^(P'+1) <= theta^(P+1), the error of the worst admitted pair.  In graded
    order the alphas of one beta with |alpha| + |beta| <= P' are 0, 1, ..., n - 1 (a prefix of
    its group of the pair table), and the twelve sums of one beta stay in registers.  (Dot
    products over alpha with strength-major moments vectorise but measured 1.2x slower: the
    groups are short.)
    """
    lt = math.log(theta)
    nmax = nsz[order]
    for t in prange(targets.shape[0]):
        A = targets[t]
        tay = np.empty(nsz[order + 2])
        ker = np.empty((nmax, 7))
        for k in range(offsets[t], offsets[t + 1]):
            B = srcs[k]
            d0 = centre[A, 0] - centre[B, 0]
            d1 = centre[A, 1] - centre[B, 1]
            d2 = centre[A, 2] - centre[B, 2]
            rho = (radius[A] + radius[B]) / math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            po = order
            if rho < theta:
                po = 2 if rho <= 0.0 else min(order, max(2, int(math.ceil(
                    (order + 1) * lt / math.log(rho))) - 1))
            n_p = nsz[po]
            _taylor_ra(d0, d1, d2, a2, deg, m1, m2, nsz[po + 2], tay)
            for q in range(n_p):
                ker[q, 0] = (fac[q, 0] * tay[shift[q, 0]] + fac[q, 1] * tay[shift[q, 1]]
                             + fac[q, 2] * tay[shift[q, 2]])
                for c in range(6):
                    ker[q, 1 + c] = fac[q, 3 + c] * tay[shift[q, 3 + c]]
            mB = mom[B]
            for b in range(n_p):
                p0 = boff[b]
                l0 = 0.0
                l1 = 0.0
                l2 = 0.0
                l3 = 0.0
                l4 = 0.0
                l5 = 0.0
                l6 = 0.0
                l7 = 0.0
                l8 = 0.0
                l9 = 0.0
                l10 = 0.0
                l11 = 0.0
                for a in range(nsz[po - deg[b]]):
                    g = pg[p0 + a]
                    kl = ker[g, 0]
                    l0 += kl * mB[a, 0]
                    l1 += kl * mB[a, 1]
                    l2 += kl * mB[a, 2]
                    l3 += kl * mB[a, 3]
                    l4 += kl * mB[a, 4]
                    l5 += kl * mB[a, 5]
                    l6 += kl * mB[a, 6]
                    l7 += kl * mB[a, 7]
                    l8 += kl * mB[a, 8]
                    e0 = mB[a, 9]
                    e1 = mB[a, 10]
                    e2 = mB[a, 11]
                    # Psi_k = sum_l d_k d_l R e_l, kl order 00, 11, 22, 12, 02, 01
                    l9 += ker[g, 1] * e0 + ker[g, 6] * e1 + ker[g, 5] * e2
                    l10 += ker[g, 6] * e0 + ker[g, 2] * e1 + ker[g, 4] * e2
                    l11 += ker[g, 5] * e0 + ker[g, 4] * e1 + ker[g, 3] * e2
                lb = loc[A, b]
                lb[0] += l0
                lb[1] += l1
                lb[2] += l2
                lb[3] += l3
                lb[4] += l4
                lb[5] += l5
                lb[6] += l6
                lb[7] += l7
                lb[8] += l8
                lb[9] += l9
                lb[10] += l10
                lb[11] += l11


@njit(parallel=True, **_JIT)
def _l2l(nodes, child0, nchild, centre, par, n_p, pa, pb, pg, pc, loc):  # pragma: no cover
    for t in prange(nodes.shape[0]):
        c = nodes[t]
        d = np.empty(n_p)
        for ch in range(child0[c], child0[c] + nchild[c]):
            _monomials(centre[ch, 0] - centre[c, 0], centre[ch, 1] - centre[c, 1],
                       centre[ch, 2] - centre[c, 2], par, n_p, d)
            for p in range(pa.shape[0]):
                f = pc[p] * d[pa[p]]
                g = pg[p]
                b = pb[p]
                for s in range(_NSTR):
                    loc[ch, b, s] += f * loc[c, g, s]


@njit(parallel=True, **_JIT)
def _near_and_far(leaves, offsets, rng, start, end, centre, tgt, src, c1, c2, a2, par, n_p,
                  gi, gf, loc, gx, gxi, erow):  # pragma: no cover - compiled
    """Per leaf: direct sums over its near source cells, plus L2P of its local expansion."""
    kappa = c2 / c1
    for t in prange(leaves.shape[0]):
        A = leaves[t]
        mono = np.empty(n_p)
        fld = np.empty(_NSTR)
        grd = np.empty((3, _NSTR))
        i0 = start[A]
        acc = near_rows(tgt, src, rng, offsets[t], offsets[t + 1], i0, end[A], kappa, a2)
        for i in range(i0, end[A]):
            ac = acc[i - i0]
            e_near = finish_grad(tgt, i, kappa, c1, (ac[0], ac[1], ac[2], ac[3], ac[4], ac[5],
                                                     ac[6], ac[7], ac[8], ac[9], ac[10]), gx, gxi)
            # far field: local expansion and its gradient at t = x_i - c_A
            _local_fields(tgt[0, i] - centre[A, 0], tgt[1, i] - centre[A, 1],
                          tgt[2, i] - centre[A, 2], loc[A], par, n_p, gi, gf, mono, fld, grd)
            erow[i] = e_near + far_contraction(tgt, i, c1, c2, fld, grd, gx, gxi)


@njit(**_JIT)
def near_rows(tgt, src, rng, k0, k1, i0, i1, kappa, a2):  # pragma: no cover - compiled
    """The direct sums (11 per target) of the targets i0:i1 over the near source ranges
    rng[k0:k1] (both trees): source ranges outside, targets inside, so that a range stays in
    L1 while the leaf sweeps it."""
    acc = np.zeros((i1 - i0, 11))
    for k in range(k0, k1):
        for i in range(i0, i1):
            r = grad_row(target_terms(tgt, i, kappa), src, rng[k, 0], rng[k, 1], a2)
            for c in range(11):
                acc[i - i0, c] += r[c]
    return acc


@njit(**_JIT)
def near_stress(pts, i, src, rng, k0, k1, k2, k3, a2):  # pragma: no cover - compiled
    """The direct stress sums (xx, yy, zz, yz, xz, xy) at point i over the near source ranges
    rng[k0:k1] (both trees)."""
    acc = np.zeros(6)
    for kk in range(k0, k1):
        r = stress_row(pts[0, i], pts[1, i], pts[2, i], src, rng[kk, 0], rng[kk, 1], k2, k3, a2)
        for c in range(6):
            acc[c] += r[c]
    return acc


@njit(**_JIT)
def far_contraction(tgt, i, c1, c2, fld, grd, gx, gxi):  # pragma: no cover - compiled
    """Add the far fields' share of target i's gradients to ``gx``, ``gxi`` and return its
    share of the energy row, from the twelve fields ``fld`` and their gradients ``grd`` at the
    target (the L2P of both trees: this Cartesian one and :mod:`.farfield_laplace`):
    dK/dxi_n = c1 (2 b_m Phi_mn - b_n tr Phi) + c2 (Psi x b)_n, dK/dx_d the same with the
    gradients (p = b.xi, f = b x xi of the target)."""
    b0 = tgt[3, i]
    b1 = tgt[4, i]
    b2 = tgt[5, i]
    x0 = tgt[6, i]
    x1 = tgt[7, i]
    x2 = tgt[8, i]
    si = b0 * x0 + b1 * x1 + b2 * x2
    f0 = b1 * x2 - b2 * x1
    f1 = b2 * x0 - b0 * x2
    f2 = b0 * x1 - b1 * x0
    tr = fld[0] + fld[4] + fld[8]
    g0 = c1 * (2.0 * (b0 * fld[0] + b1 * fld[3] + b2 * fld[6]) - b0 * tr) + c2 * (
        fld[10] * b2 - fld[11] * b1)
    g1 = c1 * (2.0 * (b0 * fld[1] + b1 * fld[4] + b2 * fld[7]) - b1 * tr) + c2 * (
        fld[11] * b0 - fld[9] * b2)
    g2 = c1 * (2.0 * (b0 * fld[2] + b1 * fld[5] + b2 * fld[8]) - b2 * tr) + c2 * (
        fld[9] * b1 - fld[10] * b0)
    gxi[i, 0] += g0
    gxi[i, 1] += g1
    gxi[i, 2] += g2
    for d in range(3):
        bpt = 0.0
        for mm in range(3):
            bm = b0 if mm == 0 else (b1 if mm == 1 else b2)
            bpt += bm * (x0 * grd[d, 3 * mm] + x1 * grd[d, 3 * mm + 1] + x2 * grd[d, 3 * mm + 2])
        gx[i, d] += c1 * (2.0 * bpt - si * (grd[d, 0] + grd[d, 4] + grd[d, 8])) + c2 * (
            f0 * grd[d, 9] + f1 * grd[d, 10] + f2 * grd[d, 11])
    return g0 * x0 + g1 * x1 + g2 * x2


@njit(**_JIT)
def far_stress(grd, acc, c1, c2, sg, out, i):  # pragma: no cover - compiled
    """out[i] = the near rows' sums ``acc`` (xx, yy, zz, yz, xz, xy, times c2) plus the far
    fields' stress from their gradients ``grd`` at the point (both trees):
    sigma_ab = c1 (eps_ima d_i Phi_bm + eps_imb d_i Phi_am) + c2 (d_a Psi_b - delta_ab d_k Psi_k),
    symmetrised; ``sg`` a (3, 3) scratch."""
    div = grd[0, 9] + grd[1, 10] + grd[2, 11]
    for a_ in range(3):
        for b_ in range(3):
            v = 0.0
            for i_ in range(3):
                for m_ in range(3):
                    # Levi-Civita eps_{i m a}
                    ea = (i_ - m_) * (m_ - a_) * (a_ - i_) / 2
                    eb = (i_ - m_) * (m_ - b_) * (b_ - i_) / 2
                    if ea != 0:
                        v += ea * grd[i_, 3 * b_ + m_]
                    if eb != 0:
                        v += eb * grd[i_, 3 * a_ + m_]
            sg[a_, b_] = c1 * v + c2 * grd[a_, 9 + b_]
        sg[a_, a_] -= c2 * div
    out[i, 0, 0] = c2 * acc[0] + sg[0, 0]
    out[i, 1, 1] = c2 * acc[1] + sg[1, 1]
    out[i, 2, 2] = c2 * acc[2] + sg[2, 2]
    out[i, 1, 2] = out[i, 2, 1] = c2 * acc[3] + 0.5 * (sg[1, 2] + sg[2, 1])
    out[i, 0, 2] = out[i, 2, 0] = c2 * acc[4] + 0.5 * (sg[0, 2] + sg[2, 0])
    out[i, 0, 1] = out[i, 1, 0] = c2 * acc[5] + 0.5 * (sg[0, 1] + sg[1, 0])


@njit(**_JIT)
def _local_fields(t0, t1, t2, locA, par, n_p, gi, gf, mono, fld, grd):  # pragma: no cover
    """The twelve far fields and their gradients at offset t from the cell centre (L2P)."""
    _monomials(t0, t1, t2, par, n_p, mono)
    for s in range(_NSTR):
        fld[s] = 0.0
        grd[0, s] = 0.0
        grd[1, s] = 0.0
        grd[2, s] = 0.0
    for q in range(n_p):
        mq = mono[q]
        for s in range(_NSTR):
            fld[s] += mq * locA[q, s]
    for q in range(gi.shape[0]):
        mq = mono[q]
        for d in range(3):
            f = mq * gf[q, d]
            g = gi[q, d]
            for s in range(_NSTR):
                grd[d, s] += f * locA[g, s]


@njit(parallel=True, **_JIT)
def _stress_near_and_far(leaves, offsets, rng, start, end, centre, pts, src, c1, c2, a2, par,
                         n_p, gi, gf, loc, out):  # pragma: no cover - compiled
    """Stress at the (sorted) points: direct over near ranges, plus the local expansion:
    sigma_ab = c1 (eps_ima d_i Phi_bm + eps_imb d_i Phi_am) + c2 (d_a Psi_b - delta_ab d_k Psi_k)
    (the stress of :func:`.pair_kernels.stress_rows` written with the fields)."""
    k = c1 / c2
    k2 = 2.0 * k
    k3 = 3.0 * a2 * k
    for t in prange(leaves.shape[0]):
        A = leaves[t]
        mono = np.empty(n_p)
        fld = np.empty(_NSTR)
        grd = np.empty((3, _NSTR))
        sg = np.empty((3, 3))
        for i in range(start[A], end[A]):
            acc = near_stress(pts, i, src, rng, offsets[t], offsets[t + 1], k2, k3, a2)
            _local_fields(pts[0, i] - centre[A, 0], pts[1, i] - centre[A, 1],
                          pts[2, i] - centre[A, 2], loc[A], par, n_p, gi, gf, mono, fld, grd)
            far_stress(grd, acc, c1, c2, sg, out, i)


def _merged_ranges(tg, off, sr, start, end):
    """Per target leaf, its near source cells as maximal contiguous index ranges (sibling
    cells are adjacent in Morton order), so the row kernel runs over long unit-stride loops."""
    ranges = []
    offsets = [0]
    for t in range(tg.shape[0]):
        s0 = np.sort(start[sr[off[t]:off[t + 1]]])
        e0 = np.sort(end[sr[off[t]:off[t + 1]]])
        brk = np.flatnonzero(s0[1:] != e0[:-1]) + 1
        lo = s0[np.r_[0, brk]]
        hi = e0[np.r_[brk - 1, s0.shape[0] - 1]]
        ranges.append(np.stack([lo, hi], axis=1))
        offsets.append(offsets[-1] + lo.shape[0])
    return np.ascontiguousarray(np.vstack(ranges)), np.array(offsets, np.int64)


def _group(pairs: np.ndarray, n_nodes: int,
           balance: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pairs (target, source) grouped by target: (targets, offsets, sources).

    ``balance``: the targets dealt to the threads by their work (pairs; :func:`_dealt`).  In
    target order the M2L's blocks were uneven (the 1e6-monopole evaluation kept 1.44 of 2 cores
    busy).  Each target's sums stay its own, in the same order, so the results are the same
    bits."""
    if pairs.shape[0] == 0:
        return np.zeros(0, np.int64), np.zeros(1, np.int64), np.zeros(0, np.int64)
    order = np.argsort(pairs[:, 0], kind="stable")
    p = pairs[order]
    targets, first = np.unique(p[:, 0], return_index=True)
    offsets = np.append(first, p.shape[0]).astype(np.int64)
    targets, sources = targets.astype(np.int64), np.ascontiguousarray(p[:, 1])
    if balance:
        return _dealt(targets, offsets, sources, np.diff(offsets))
    return targets, offsets, sources


def _dealt(rows: np.ndarray, offsets: np.ndarray, data: np.ndarray, work: np.ndarray):
    """The CSR rows (rows, offsets, data) reordered so that a ``prange`` over them, which
    numba's OpenMP and workqueue layers cut into one contiguous block per thread, gives each
    thread about the same ``work``: sorted by work, dealt round-robin to the blocks.  Each row
    keeps its entries in their order."""
    if rows.shape[0] < 2:
        return rows, offsets, data
    n = max(1, int(get_num_threads()))
    by_work = np.argsort(-np.asarray(work), kind="stable")
    perm = np.concatenate([by_work[k::n] for k in range(n)])
    lens = np.diff(offsets)[perm]
    new_off = np.zeros(perm.shape[0] + 1, np.int64)
    np.cumsum(lens, out=new_off[1:])
    idx = np.repeat(offsets[perm] - new_off[:-1], lens) + np.arange(int(new_off[-1]))
    return rows[perm], new_off, np.ascontiguousarray(data[idx])


def _balanced_leaves(leaves, ranges, range_offsets, start, end):
    """The near field's leaves (with their source ranges) dealt by their pairs (targets in
    the leaf times sources in its ranges) as :func:`_dealt` does; each leaf writes only its own
    rows, so the results are the same bits."""
    span = (ranges[:, 1] - ranges[:, 0]).astype(np.int64)
    if span.size == 0:
        return leaves, ranges, range_offsets
    sources = np.add.reduceat(span, np.minimum(range_offsets[:-1], span.size - 1))
    sources = np.where(np.diff(range_offsets) > 0, sources, 0)
    work = (end[leaves] - start[leaves]) * sources
    leaves, range_offsets, ranges = _dealt(leaves, range_offsets, ranges, work)
    return leaves, ranges, range_offsets


class _Expansions:
    """The tree of a cloud (Morton order) with the local expansions of its far fields."""

    def __init__(self, x, b, xi, a, params: FMMParams, stats: dict | None):
        P, theta, leaf_size, direct_pairs = params
        t0 = time.perf_counter()
        c0 = time.process_time()  # CPU time of all threads: honest on a shared machine
        tab = _tables(P)
        (n_p, deg, m1, m2, par, shift, fac, pa, pb, pg, pc, boff, gi, gf) = tab
        lo = x.min(axis=0)
        ext = float((x.max(axis=0) - lo).max())
        size = ext * (1.0 + 1e-9) if ext > 0 else 1.0  # all at one point: one cell
        codes = _morton(x, lo, size)
        order = np.argsort(codes, kind="stable")
        codes = codes[order]
        xs, bs, ts = x[order], b[order], xi[order]
        start, end, level, child0, nchild, centre, radius = _build_tree(
            codes, np.ascontiguousarray(xs), lo, size, leaf_size)
        nn = start.shape[0]
        m2l, p2p = _walk(start, end, child0, nchild, centre, radius, theta, direct_pairs, 0.0)
        t1 = time.perf_counter()
        c1 = time.process_time()
        loc = np.zeros((nn, n_p, _NSTR))
        if m2l.shape[0]:
            # strengths: xi_m b_n (row-major m, n) and e = b x xi
            q = strengths(bs, ts)
            mom = np.zeros((nn, n_p, _NSTR))
            _p2m(start, end, nchild, centre, xs, q, par, n_p, mom)
            for lv in range(int(level.max()) - 1, -1, -1):
                nodes = np.flatnonzero((level == lv) & (nchild > 0))
                _m2m(nodes, child0, nchild, centre, par, n_p, pa, pb, pg, pc, mom)
            tg, off, sr = _group(m2l, nn, balance=True)
            nsz = np.array([(n + 1) * (n + 2) * (n + 3) // 6 for n in range(P + 3)], np.int64)
            qf = _factorials(P)
            mom *= 1.0 / qf[None, :, None]
            _m2l(tg, off, sr, centre, radius, a * a, theta, P, nsz, deg, m1, m2, shift,
                 fac * qf[:, None], boff, pg, mom, loc)
            del mom
            loc *= 1.0 / qf[None, :, None]
            for lv in range(int(level.max())):
                nodes = np.flatnonzero((level == lv) & (nchild > 0))
                _l2l(nodes, child0, nchild, centre, par, n_p, pa, pb, pg, pc, loc)
        t2 = time.perf_counter()
        c2 = time.process_time()
        tg, off, sr = _group(p2p, nn)
        # every leaf is a target of its own direct pair, so tg lists all leaves
        assert tg.shape[0] == int(np.count_nonzero(nchild == 0))
        self.leaves, self.ranges, self.range_offsets = _balanced_leaves(
            tg, *_merged_ranges(tg, off, sr, start, end), start, end)
        self.order, self.xs, self.bs, self.ts = order, xs, bs, ts
        self.start, self.end, self.centre, self.loc = start, end, centre, loc
        self.par, self.n_p, self.gi, self.gf = par, n_p, gi, gf
        if stats is not None:
            near = int(np.sum((end[p2p[:, 0]] - start[p2p[:, 0]])
                              * (end[p2p[:, 1]] - start[p2p[:, 1]])))
            stats.update(nodes=nn, leaves=int(tg.shape[0]), m2l=int(m2l.shape[0]),
                         p2p=int(p2p.shape[0]), near_pairs=near, order=P, theta=theta,
                         t_tree=t1 - t0, t_far=t2 - t1, cpu_tree=c1 - c0, cpu_far=c2 - c1,
                         expansion_bytes=2 * loc.nbytes if m2l.shape[0] else loc.nbytes)

    def unsort(self, arr: np.ndarray) -> np.ndarray:
        return unsort(self.order, arr)


def fmm_energy_and_gradients(x: np.ndarray, b: np.ndarray, xi: np.ndarray, c1: float, c2: float,
                             a: float, params: FMMParams, stats: dict | None = None):
    """E, dE/dx, dE/dxi of the monopole cloud by the tree code (see the module docstring).

    ``stats``, if given, receives the tree's size, interaction counts and phase times.
    """
    T = _Expansions(x, b, xi, a, params, stats)
    t0 = time.perf_counter()
    c0 = time.process_time()
    m = x.shape[0]
    tgt = pack_targets(T.xs, T.bs, T.ts)
    src = pack_sources(T.xs, T.bs, T.ts)
    gx = np.empty((m, 3))
    gxi = np.empty((m, 3))
    erow = np.empty(m)
    _near_and_far(T.leaves, T.range_offsets, T.ranges, T.start, T.end, T.centre, tgt, src, c1,
                  c2, a * a, T.par, T.n_p, T.gi, T.gf, T.loc, gx, gxi, erow)
    if stats is not None:
        stats["t_near"] = time.perf_counter() - t0
        stats["cpu_near"] = time.process_time() - c0
    return 0.5 * float(erow.sum()), T.unsort(gx), T.unsort(gxi)


def fmm_stress(points: np.ndarray, x: np.ndarray, b: np.ndarray, xi: np.ndarray, c1: float,
               c2: float, a: float, params: FMMParams, stats: dict | None = None) -> np.ndarray:
    """Stress (P, 3, 3) of the cloud at ``points`` by the tree code.

    The tree is built over the monopoles and the points together (points as monopoles of zero
    strength), or over the monopoles alone when the points are the monopoles.
    """
    same = points.shape == x.shape and np.array_equal(points, x)
    if same:
        X, B, XI = x, b, xi
    else:
        z = np.zeros_like(points)
        X, B, XI = np.vstack([x, points]), np.vstack([b, z]), np.vstack([xi, z])
    T = _Expansions(X, B, XI, a, params, stats)
    out = np.empty((X.shape[0], 3, 3))
    _stress_near_and_far(T.leaves, T.range_offsets, T.ranges, T.start, T.end, T.centre,
                         np.ascontiguousarray(T.xs.T), pack_sources(T.xs, T.bs, T.ts), c1, c2,
                         a * a, T.par, T.n_p, T.gi, T.gf, T.loc, out)
    out = T.unsort(out)
    return out if same else out[x.shape[0]:]
