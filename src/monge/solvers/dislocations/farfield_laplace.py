r"""Far field of the non-singular pair sum split into harmonic potentials (solid harmonics).

docs/theory.md §6.5; docs/performance.md "Dislocation far field".  The tree code of
:mod:`.farfield` expands the core kernel R_a = sqrt(r.r + a^2) itself in Cartesian Taylor
series.  Far from the core the kernel is harmonic up to O((a/R)^4):

    lap R_a = 2/R_a + a^2/R_a^3 = 2/R - (3/4) a^4/R^5 + ...,
    d_k d_l R_a = d_k d_l (R + a^2/(2R)) + O(a^4/R^5),

so on a pair at distance R > g (the split gap) the twelve fields of :mod:`.farfield` are
sums of thirteen Laplace potentials of the sources y_j (e = b x xi):

    Phi_mn = 2 sum_j q_j,mn / |x - y_j|                 (9, q = xi_m b_n),
    U_l    = sum_j e_jl / |x - y_j|                      (3),
    W_c    = sum_j (y_j - c).e_j / |x - y_j| - (a^2/2) div U      (1, about a centre c),
    Psi_k  = U_k + (x - c)_l d_k U_l - d_k W_c

(d_k d_l R e_l = d_k[(x - y).e / R], so Psi is the gradient of x.U - W plus U; the a^2 term is
a dipole density, added to W's moments in the P2M).  The relative error of the split on one
pair is (3/8)(a/R)^4 for lap R_a (about 1e-6 at R = 25 a), and the tree admits a cell pair to
the far field only when its gap |c_A - c_B| - r_A - r_B exceeds g, so no pair closer than g
uses the split form: every closer pair is in the near list and summed exactly by
:func:`.pair_kernels.grad_row`.  Nothing has to be added back.

The potentials are expanded in the scaled complex solid harmonics of Helgaker, Jorgensen &
Olsen (Molecular Electronic-Structure Theory, Wiley 2000, sec. 9.13): R_nm(r) (regular) and
I_nm(r) (irregular) by their recurrences, with 1/|x - y| = sum_nm conj(R_nm(y)) I_nm(x),
R_nm(a + b) = sum_jk R_jk(a) R_{n-j,m-k}(b) and I_nm(d + t) = sum_jk (-1)^j conj(R_jk(t))
I_{n+j,m+k}(d) (checked in tests/unit/dislocations/test_farfield.py).  Multipoles
M_nm = sum q conj(R_nm(y - c)), locals phi = sum L_jk conj(R_jk(x - c)); only m >= 0 is
stored (M_{n,-m} = (-1)^m conj(M_nm) for a real potential).  The M2L is the direct O(p^4) sum
L_jk = (-1)^j sum_nm M_nm I_{n+j,m+k}(c_A - c_B) over the thirteen densities at once, each
coefficient a dot product over the source's coefficients (see :func:`_m2l`); derivatives of a
local expansion are again local expansions (d_z R_nm = R_{n-1,m}, (d_x +- i d_y) shift m),
so the L2P evaluates values only.  The tree, its walk and the near field are those of
:mod:`.farfield`.  Selected by ``[interactions] far_field = "harmonic"``; timings against
the Cartesian code and the direct sum, and the 1e6 estimate: docs/performance.md
"Dislocation far field", session 10.
"""

from __future__ import annotations

import math
import time

import numpy as np
from numba import njit, prange

from monge.solvers.dislocations import farfield as _ff
from monge.solvers.dislocations.pair_kernels import (
    finish_grad,
    pack_sources,
    pack_targets,
)

__all__ = [
    "HarmonicTreeKernel",
    "LaplaceParams",
    "laplace_energy_and_gradients",
    "laplace_parameters",
    "laplace_stress",
]

_JIT = dict(cache=True, fastmath=True, error_model="numpy")
_MAX_ORDER = 20  # highest degree of the expansions (theta closes below ~1e-7)
_NS = 13  # densities: xi_m b_n (9), e (3), (y - c).e + dipole (1)
_NM = 10  # densities translated by the M2L: xi_m b_n (9), W (1); e follows (see _m2l)
_NF = 87  # derived local expansions evaluated per target (see _leaf_expansions)


class LaplaceParams(tuple):
    """(degree p, opening angle theta, leaf size, direct-pair threshold, split gap / a)."""

    __slots__ = ()

    def __new__(cls, order: int, theta: float, leaf_size: int, direct_pairs: int,
                gap: float):
        return tuple.__new__(cls, (int(order), float(theta), int(leaf_size),
                                   int(direct_pairs), float(gap)))

    order = property(lambda s: s[0])
    theta = property(lambda s: s[1])
    leaf_size = property(lambda s: s[2])
    direct_pairs = property(lambda s: s[3])
    gap = property(lambda s: s[4])


def laplace_parameters(tolerance: float) -> LaplaceParams:
    """Degree, opening angle and split gap for a relative (rms) force tolerance in (0, 1).

    The truncation error at opening angle theta falls like theta^(p+1) (the gradients of the
    fields lose about one order); with theta = 0.5 the degree is
    p = ceil(log(tol) / log(theta)) - 2, at least 3 (18 at 1e-6); where that exceeds 20 the
    degree stays at 20 and theta = tol^(1/22) (0.433 at 1e-8).  The split error of
    a pair at distance R is (3/8)(a/R)^4 for lap R_a and 1.5 (a/R)^4 for the Hessian, so the
    gap is g = a (0.375 / tol)^(1/4), 25 a at 1e-6 (the far pairs carry a small part of the
    force: with g = 25 a the split adds ~1e-8 to the rms error).  Measured on loop clouds of
    1e4 - 1e5 monopoles: rms error of dE/dx 2.6e-7 - 3.2e-7 at 1e-6
    (tests/unit/dislocations/test_farfield.py, docs/performance.md).  Leaves hold at most 512
    monopoles (the M2L work halves and the near pairs double with each doubling of the leaf;
    with the near field vectorised the optimum lies near 550 on an AMD Zen 5, where 512 took
    the 1e6 evaluation from 90.3 s to 65.7 s of CPU against 256, at a lower error:
    docs/performance.md, "Session 13"), and separated cells whose product of counts is below
    4096 are summed directly.

    >>> laplace_parameters(1e-6).order, laplace_parameters(1e-6).theta
    (18, 0.5)
    """
    if not (0.0 < tolerance < 1.0):
        raise ValueError(f"far-field tolerance must lie in (0, 1), got {tolerance!r}")
    # below ~1e-7 the degree stops at 20 and the opening angle closes to tol^(1/22) (with
    # theta kept at 0.5, 1e-8 gave 4.0e-8 on the 1e5 cloud; at theta = 0.433, 2.9e-9)
    order, theta = _ff.order_and_angle(tolerance, 0.5, 2, 3, _MAX_ORDER)
    gap = (0.375 / tolerance) ** 0.25
    return LaplaceParams(order, theta, 512, 4096, gap)


# ---------------------------------------------------------------------------------------------
# solid harmonics, m >= 0 stored at n (n + 1) / 2 + m
# ---------------------------------------------------------------------------------------------
@njit(**_JIT)
def _regular(x, y, z, p, out):  # pragma: no cover - compiled
    """R_nm(x, y, z), 0 <= m <= n <= p (Helgaker et al. 2000, eq. 9.13.78-80)."""
    r2 = x * x + y * y + z * z
    xy = complex(x, y)
    out[0] = 1.0
    for m in range(p + 1):
        im = m * (m + 1) // 2 + m
        if m > 0:
            out[im] = -xy / (2 * m) * out[(m - 1) * m // 2 + m - 1]
        if m + 1 <= p:
            out[(m + 1) * (m + 2) // 2 + m] = z * out[im]  # (2m+1) z R_mm / (2m+1)
        for n in range(m + 2, p + 1):
            out[n * (n + 1) // 2 + m] = ((2 * n - 1) * z * out[(n - 1) * n // 2 + m]
                                         - r2 * out[(n - 2) * (n - 1) // 2 + m]) / (
                (n + m) * (n - m))


@njit(**_JIT)
def _irregular_full(x, y, z, p, half, out):  # pragma: no cover - compiled
    """I_nm(x, y, z) for 0 <= n <= p, -n <= m <= n, at n^2 + n + m (``half``: m >= 0 work)."""
    r2 = x * x + y * y + z * z
    ir2 = 1.0 / r2
    xy = complex(x, y)
    half[0] = 1.0 / math.sqrt(r2)
    for m in range(p + 1):
        im = m * (m + 1) // 2 + m
        if m > 0:
            half[im] = -(2 * m - 1) * xy * ir2 * half[(m - 1) * m // 2 + m - 1]
        if m + 1 <= p:
            half[(m + 1) * (m + 2) // 2 + m] = (2 * m + 1) * z * ir2 * half[im]
        for n in range(m + 2, p + 1):
            half[n * (n + 1) // 2 + m] = ((2 * n - 1) * z * half[(n - 1) * n // 2 + m]
                                          - ((n - 1) ** 2 - m * m)
                                          * half[(n - 2) * (n - 1) // 2 + m]) * ir2
    for n in range(p + 1):
        c = n * n + n
        h = n * (n + 1) // 2
        out[c] = half[h]
        sg = -1.0
        for m in range(1, n + 1):
            v = half[h + m]
            out[c + m] = v
            out[c - m] = sg * v.conjugate()
            sg = -sg


@njit(**_JIT)
def _get(arr, n, m):  # pragma: no cover - compiled
    """A stored (m >= 0) harmonic coefficient at any m: X_{n,-m} = (-1)^m conj(X_nm)."""
    if n < 0 or m > n or -m > n:
        return 0.0 + 0.0j
    if m >= 0:
        return arr[n * (n + 1) // 2 + m]
    v = arr[n * (n + 1) // 2 - m].conjugate()
    return -v if (m & 1) else v


@njit(**_JIT)
def _derivatives(L, p, dx, dy, dz):  # pragma: no cover - compiled
    """Coefficients of d_x, d_y, d_z of phi = sum L_jk conj(R_jk(t)) (degree p - 1).

    From R_nm(r + h) = sum R_1k(h) R_{n-1,m-k}(r) + ...: d_z conj R_nm = conj R_{n-1,m},
    d_x conj R_nm = (conj R_{n-1,m+1} - conj R_{n-1,m-1}) / 2,
    d_y conj R_nm = i (conj R_{n-1,m-1} + conj R_{n-1,m+1}) / 2.  Entries of degree >= p are 0
    (the arrays may be longer than the expansion)."""
    for h in range(p * (p + 1) // 2, dx.shape[0]):
        dx[h] = 0.0
        dy[h] = 0.0
        dz[h] = 0.0
    for j in range(p):
        for k in range(j + 1):
            h = j * (j + 1) // 2 + k
            up = _get(L, j + 1, k + 1)
            dn = _get(L, j + 1, k - 1)
            dz[h] = L[(j + 1) * (j + 2) // 2 + k]
            dx[h] = 0.5 * (dn - up)
            dy[h] = 0.5j * (up + dn)


# ---------------------------------------------------------------------------------------------
# expansions
# ---------------------------------------------------------------------------------------------
@njit(parallel=True, **_JIT)
def _p2m(start, end, nchild, centre, xs, q, a2, p, nh, mom):  # pragma: no cover
    """Multipoles of the leaves: M_nm = sum q conj(R_nm(y - c)); density 12 is
    (y - c).e conj(R_nm) + (a^2 / 2) e.grad conj(R_nm) (the dipole -(a^2/2) div U).

    The sums run density-major over real and imaginary parts (``Mr[s, h]``), so that the
    innermost loop is over the harmonics h with a run-time trip count and vectorises; with the
    13 densities innermost LLVM unrolls them and stays scalar (as in :func:`_m2l`)."""
    for c in prange(start.shape[0]):
        if nchild[c] != 0:
            continue
        R = np.empty(nh, np.complex128)
        Rr = np.empty(nh)
        Ri = np.empty(nh)
        Dr = np.empty(nh)
        Di = np.empty(nh)
        Mr = np.zeros((_NS, nh))
        Mi = np.zeros((_NS, nh))
        for j in range(start[c], end[c]):
            t0 = xs[j, 0] - centre[c, 0]
            t1 = xs[j, 1] - centre[c, 1]
            t2 = xs[j, 2] - centre[c, 2]
            _regular(t0, t1, t2, p, R)
            e0, e1, e2 = q[j, 9], q[j, 10], q[j, 11]  # e = b x xi
            ye = t0 * e0 + t1 * e1 + t2 * e2
            ep = 0.5 * complex(e0, e1)  # (e_x + i e_y) / 2
            em = ep.conjugate()
            for n in range(p + 1):
                for m in range(n + 1):
                    h = n * (n + 1) // 2 + m
                    # e.grad conj R_nm = e_z cR_{n-1,m} - (e_x - i e_y)/2 cR_{n-1,m-1}
                    #                    + (e_x + i e_y)/2 cR_{n-1,m+1}
                    dip = (e2 * _get(R, n - 1, m).conjugate()
                           - em * _get(R, n - 1, m - 1).conjugate()
                           + ep * _get(R, n - 1, m + 1).conjugate())
                    Dr[h] = 0.5 * a2 * dip.real
                    Di[h] = 0.5 * a2 * dip.imag
            for h in range(nh):
                Rr[h] = R[h].real
                Ri[h] = -R[h].imag
            for s in range(12):
                qs = q[j, s]
                for h in range(nh):
                    Mr[s, h] += qs * Rr[h]
                    Mi[s, h] += qs * Ri[h]
            for h in range(nh):
                Mr[12, h] += ye * Rr[h] + Dr[h]
                Mi[12, h] += ye * Ri[h] + Di[h]
        for h in range(nh):
            for s in range(_NS):
                mom[c, h, s] = complex(Mr[s, h], Mi[s, h])


@njit(parallel=True, **_JIT)
def _m2m(nodes, child0, nchild, centre, p, nh, mom):  # pragma: no cover - compiled
    """M_nm(parent) += sum_jk M_jk(child) conj(R_{n-j,m-k}(c_child - c_parent))."""
    for t in prange(nodes.shape[0]):
        c = nodes[t]
        R = np.empty(nh, np.complex128)
        Mc = np.empty((nh, _NS), np.complex128)
        for ch in range(child0[c], child0[c] + nchild[c]):
            d0 = centre[ch, 0] - centre[c, 0]
            d1 = centre[ch, 1] - centre[c, 1]
            d2 = centre[ch, 2] - centre[c, 2]
            _regular(d0, d1, d2, p, R)
            for h in range(nh):
                for s in range(_NS):
                    Mc[h, s] = mom[ch, h, s]
                # W about the parent: (y - c_p).e = (y - c_ch).e + (c_ch - c_p).e
                Mc[h, 12] += d0 * mom[ch, h, 9] + d1 * mom[ch, h, 10] + d2 * mom[ch, h, 11]
            for n in range(p + 1):
                for m in range(n + 1):
                    h = n * (n + 1) // 2 + m
                    for j in range(n + 1):
                        for k in range(-j, j + 1):
                            if abs(m - k) > n - j:
                                continue
                            cr = _get(R, n - j, m - k).conjugate()
                            hk = j * (j + 1) // 2 + abs(k)
                            if k >= 0:
                                for s in range(_NS):
                                    mom[c, h, s] += cr * Mc[hk, s]
                            else:
                                f = -cr if (k & 1) else cr
                                for s in range(_NS):
                                    mom[c, h, s] += f * Mc[hk, s].conjugate()


@njit(parallel=True, **_JIT)
def _split_moments(mom):  # pragma: no cover - compiled
    """Real and imaginary parts (node, density, h) of the moments the M2L reads: xi_m b_n
    (rows 0-8) and W (row 9)."""
    nn, nh = mom.shape[0], mom.shape[1]
    mre = np.empty((nn, _NM, nh))
    mim = np.empty((nn, _NM, nh))
    for c in prange(nn):
        for h in range(nh):
            for s in range(9):
                mre[c, s, h] = mom[c, h, s].real
                mim[c, s, h] = mom[c, h, s].imag
            mre[c, 9, h] = mom[c, h, 12].real
            mim[c, 9, h] = mom[c, h, 12].imag
    return mre, mim


@njit(parallel=True, **_JIT)
def _m2l(targets, offsets, srcs, centre, radius, theta, p, nh, mre, mim, loc):  # pragma: no cover
    """L_jk(A) += (-1)^j sum_nm M_nm(B) I_{n+j,m+k}(c_A - c_B), all densities at once.

    The expansion is truncated at total degree n + j <= p, so I is needed to degree p only.
    The terms m and -m are taken together: with M_{n,-m} = (-1)^m conj(M_nm) = a - i b,
    M_nm I_{N,k+m} + M_{n,-m} I_{N,k-m} = a (I_{N,k+m} + (-1)^m I_{N,k-m})
    + b i (I_{N,k+m} - (-1)^m I_{N,k-m}): 4 real multiply-adds per density and (n, m >= 0)
    instead of 8 (two complex products; docs/performance.md "Session 10").

    Each local coefficient (j, k) is a dot product over the source coefficients q = (n, m),
    n <= p - j: the row's four coefficient vectors are gathered from I once, and the moments
    are stored density-major (``Ma[s, q]``), so the innermost loop runs over contiguous q
    with its sums in registers, two densities per pass sharing the coefficient loads.  With
    the densities innermost (the previous layout) LLVM unrolled the 13-long loop and left it
    scalar, and the M2L took 1.8-2.1x the time (docs/performance.md "Session 15").
    A pair at separation ratio rho < theta is truncated at the degree p' with
    rho^(p'+1) <= theta^(p+1), as in :mod:`.farfield`.

    Only 10 of the 13 densities are translated: e = b x xi is the antisymmetric part of
    xi (x) b (e_0 = q_7 - q_5, e_1 = q_2 - q_6, e_2 = q_3 - q_1 with q_{3m+n} = xi_m b_n), and
    the M2L is linear in the density, so the local expansions of e are those differences of
    the xi_m b_n ones (five passes of two densities instead of seven: docs/performance.md
    "Session 16").  W is translated with the moments of e of B, formed in the same way.  The
    moments come split and density-major (:func:`_split_moments`): 10/13 of the bytes, read
    in order, which matters once the expansions outgrow the caches (0.5 GB at 1e6 monopoles).
    """
    lt = math.log(theta)
    for t in prange(targets.shape[0]):
        A = targets[t]
        half = np.empty((p + 1) * (p + 2) // 2, np.complex128)
        Ifl = np.empty((p + 1) * (p + 1), np.complex128)
        Ir = np.empty((p + 1) * (p + 1))
        Ii = np.empty((p + 1) * (p + 1))
        # density-major moments: rows 0-8 xi_m b_n, row 9 W
        Ma = np.zeros((_NM, nh))
        Mb = np.zeros((_NM, nh))
        cr = np.empty(nh)
        ci = np.empty(nh)
        # the m = 0 entries of the B coefficients stay zero (M_n0 is real)
        dr = np.zeros(nh)
        di = np.zeros(nh)
        lr = np.zeros((nh, _NM))
        li = np.zeros((nh, _NM))
        for kk in range(offsets[t], offsets[t + 1]):
            B = srcs[kk]
            d0 = centre[A, 0] - centre[B, 0]
            d1 = centre[A, 1] - centre[B, 1]
            d2 = centre[A, 2] - centre[B, 2]
            rho = (radius[A] + radius[B]) / math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            po = p
            if rho < theta:
                po = 2 if rho <= 0.0 else min(p, max(2, int(math.ceil(
                    (p + 1) * lt / math.log(rho))) - 1))
            _irregular_full(d0, d1, d2, po, half, Ifl)
            for q in range((po + 1) * (po + 1)):
                Ir[q] = Ifl[q].real
                Ii[q] = Ifl[q].imag
            # moments of B, W_B moved to W about c_A: W_A = W_B - d.U
            nq0 = (po + 1) * (po + 2) // 2
            for s in range(9):
                for h in range(nq0):
                    Ma[s, h] = mre[B, s, h]
                    Mb[s, h] = mim[B, s, h]
            for h in range(nq0):
                Ma[9, h] = mre[B, 9, h] - (d0 * (mre[B, 7, h] - mre[B, 5, h])
                                           + d1 * (mre[B, 2, h] - mre[B, 6, h])
                                           + d2 * (mre[B, 3, h] - mre[B, 1, h]))
                Mb[9, h] = mim[B, 9, h] - (d0 * (mim[B, 7, h] - mim[B, 5, h])
                                           + d1 * (mim[B, 2, h] - mim[B, 6, h])
                                           + d2 * (mim[B, 3, h] - mim[B, 1, h]))
            for j in range(po + 1):
                sj = -1.0 if (j & 1) else 1.0
                nq = (po - j + 1) * (po - j + 2) // 2
                for k in range(j + 1):
                    for n in range(po - j + 1):
                        N = n + j
                        cI = N * N + N + k
                        h0 = n * (n + 1) // 2
                        # m = 0: M_n0 is real
                        cr[h0] = Ir[cI]
                        ci[h0] = Ii[cI]
                        sg = 1.0
                        for m in range(1, n + 1):
                            sg = -sg
                            pr = Ir[cI + m]
                            pi = Ii[cI + m]
                            qr = sg * Ir[cI - m]
                            qi = sg * Ii[cI - m]
                            cr[h0 + m] = pr + qr
                            ci[h0 + m] = pi + qi
                            dr[h0 + m] = qi - pi  # i (P - Q)
                            di[h0 + m] = pr - qr
                    h = j * (j + 1) // 2 + k
                    for s in range(0, _NM, 2):
                        ar0 = 0.0
                        ai0 = 0.0
                        ar1 = 0.0
                        ai1 = 0.0
                        for q in range(nq):
                            c_r = cr[q]
                            c_i = ci[q]
                            d_r = dr[q]
                            d_i = di[q]
                            a = Ma[s, q]
                            b = Mb[s, q]
                            ar0 += a * c_r + b * d_r
                            ai0 += a * c_i + b * d_i
                            a = Ma[s + 1, q]
                            b = Mb[s + 1, q]
                            ar1 += a * c_r + b * d_r
                            ai1 += a * c_i + b * d_i
                        lr[h, s] += sj * ar0
                        li[h, s] += sj * ai0
                        lr[h, s + 1] += sj * ar1
                        li[h, s + 1] += sj * ai1
        for h in range(nh):
            for s in range(9):
                loc[A, h, s] += complex(lr[h, s], li[h, s])
            loc[A, h, 9] += complex(lr[h, 7] - lr[h, 5], li[h, 7] - li[h, 5])
            loc[A, h, 10] += complex(lr[h, 2] - lr[h, 6], li[h, 2] - li[h, 6])
            loc[A, h, 11] += complex(lr[h, 3] - lr[h, 1], li[h, 3] - li[h, 1])
            loc[A, h, 12] += complex(lr[h, 9], li[h, 9])


@njit(parallel=True, **_JIT)
def _l2l(nodes, child0, nchild, centre, p, nh, loc):  # pragma: no cover - compiled
    """L_j'k'(child) += sum_jk L_jk conj(R_{j-j',k-k'}(c_child - c)); W moves with U."""
    for t in prange(nodes.shape[0]):
        c = nodes[t]
        R = np.empty(nh, np.complex128)
        for ch in range(child0[c], child0[c] + nchild[c]):
            d0 = centre[ch, 0] - centre[c, 0]
            d1 = centre[ch, 1] - centre[c, 1]
            d2 = centre[ch, 2] - centre[c, 2]
            _regular(d0, d1, d2, p, R)
            acc = np.zeros((nh, _NS), np.complex128)
            for j2 in range(p + 1):
                for k2 in range(j2 + 1):
                    h2 = j2 * (j2 + 1) // 2 + k2
                    for j in range(j2, p + 1):
                        for k in range(-j, j + 1):
                            if abs(k - k2) > j - j2:
                                continue
                            cr = _get(R, j - j2, k - k2).conjugate()
                            hk = j * (j + 1) // 2 + abs(k)
                            if k >= 0:
                                for s in range(_NS):
                                    acc[h2, s] += cr * loc[c, hk, s]
                            else:
                                f = -cr if (k & 1) else cr
                                for s in range(_NS):
                                    acc[h2, s] += f * loc[c, hk, s].conjugate()
            for h in range(nh):
                # W about the child: W_ch = W_c - (c_ch - c).U
                acc[h, 12] -= d0 * acc[h, 9] + d1 * acc[h, 10] + d2 * acc[h, 11]
                for s in range(_NS):
                    loc[ch, h, s] += acc[h, s]


@njit(**_JIT)
def _leaf_expansions(locA, p, nh, Fr, Fi):  # pragma: no cover - compiled
    """The 87 expansions evaluated per target, from the 13 local expansions of a leaf:
    0-8 Phi_s (2 L_s), 9 + 3s + d d_d Phi_s, 36 + l U_l, 39 + 3l + k d_k U_l,
    48 + 9l + 3k + d d_d d_k U_l, 75 + k d_k W, 78 + 3k + d d_d d_k W."""
    L = np.empty(nh, np.complex128)
    dd = np.empty((3, nh), np.complex128)
    d2 = np.empty((3, nh), np.complex128)
    for s in range(_NS):
        for h in range(nh):
            L[h] = locA[h, s]
        if s < 9:
            for h in range(nh):
                Fr[h, s] = 2.0 * L[h].real
                Fi[h, s] = 2.0 * L[h].imag
        elif s < 12:
            for h in range(nh):
                Fr[h, 36 + s - 9] = L[h].real
                Fi[h, 36 + s - 9] = L[h].imag
        _derivatives(L, p, dd[0], dd[1], dd[2])
        for k in range(3):
            if s < 9:
                f = 9 + 3 * s + k
                for h in range(nh):
                    Fr[h, f] = 2.0 * dd[k, h].real
                    Fi[h, f] = 2.0 * dd[k, h].imag
                continue
            f = 39 + 3 * (s - 9) + k if s < 12 else 75 + k
            for h in range(nh):
                Fr[h, f] = dd[k, h].real
                Fi[h, f] = dd[k, h].imag
            _derivatives(dd[k], p - 1, d2[0], d2[1], d2[2])
            for d in range(3):
                f = 48 + 9 * (s - 9) + 3 * k + d if s < 12 else 78 + 3 * k + d
                for h in range(nh):
                    Fr[h, f] = d2[d, h].real
                    Fi[h, f] = d2[d, h].imag


_NB = 32  # targets per L2P block (see _l2p_block)


@njit(**_JIT)
def _l2p_block(pts, i0, nb, c0, c1, c2, inv_s, Fr, Fi, p, nh, R, WR, WI, V):
    """The 87 expansions of :func:`_leaf_expansions` at the targets i0:i0+nb (offsets from the
    leaf centre c, in units of s = a): V[f, i] = sum_h w_h(t_i) F_hf, with w = R_h0,
    2 Re R_hm, 2 Im R_hm (m > 0), the real form of sum_nm R_nm L_nm over m = -n..n.

    The targets are innermost (``V[f, i]``, ``WR[h, i]``): the loop over them has a run-time
    trip count and vectorises, and each coefficient pair F_hf is loaded once per block, not
    once per target (the previous per-target loop over the 87 expansions was unrolled by LLVM
    and stayed scalar: docs/performance.md "Session 16")."""  # pragma: no cover - compiled
    for k in range(nb):
        _regular((pts[0, i0 + k] - c0) * inv_s, (pts[1, i0 + k] - c1) * inv_s,
                 (pts[2, i0 + k] - c2) * inv_s, p, R)
        for n in range(p + 1):
            h0 = n * (n + 1) // 2
            WR[h0, k] = R[h0].real
            WI[h0, k] = R[h0].imag
            for m in range(1, n + 1):
                WR[h0 + m, k] = 2.0 * R[h0 + m].real
                WI[h0 + m, k] = 2.0 * R[h0 + m].imag
    for f in range(_NF):
        for k in range(nb):
            V[f, k] = 0.0
    for h in range(nh):
        for f in range(_NF):
            a = Fr[h, f]
            b = Fi[h, f]
            for k in range(nb):
                V[f, k] += a * WR[h, k] + b * WI[h, k]


@njit(**_JIT)
def _fields(V, k, t0, t1, t2, inv_s, fld, grd):  # pragma: no cover - compiled
    """The twelve fields of :mod:`.farfield` (Phi_mn, Psi_k) and their gradients at target k
    of an L2P block (:func:`_l2p_block`), offset t from the leaf centre:
    Psi_k = U_k + t_l d_k U_l - d_k W, d_i Psi_k = d_i U_k + d_k U_i + t_l d_i d_k U_l - d_i d_k W.

    The expansions are in units of s = a (lengths times inv_s = 1/a), so that their terms
    r^n / (n+m)! and (n-m)! / r^(n+1) stay in range whatever the case's length unit; every
    field is a 1/R potential (Phi, U, Psi scale as 1/s, their gradients as 1/s^2)."""
    t0 *= inv_s
    t1 *= inv_s
    t2 *= inv_s
    g_s = inv_s * inv_s
    for s in range(9):
        fld[s] = inv_s * V[s, k]
        for d in range(3):
            grd[d, s] = g_s * V[9 + 3 * s + d, k]
    for c in range(3):
        fld[9 + c] = inv_s * (V[36 + c, k] + t0 * V[39 + c, k] + t1 * V[42 + c, k]
                              + t2 * V[45 + c, k] - V[75 + c, k])
        for i in range(3):
            grd[i, 9 + c] = g_s * (V[39 + 3 * c + i, k] + V[39 + 3 * i + c, k]
                                   + t0 * V[48 + 3 * c + i, k] + t1 * V[57 + 3 * c + i, k]
                                   + t2 * V[66 + 3 * c + i, k] - V[78 + 3 * c + i, k])


@njit(parallel=True, **_JIT)
def _near_and_far(leaves, offsets, rng, start, end, centre, tgt, src, c1, c2, a2, inv_s, p, nh,
                  loc, gx, gxi, erow):  # pragma: no cover - compiled
    """Per leaf: direct sums over its near source ranges, plus the far fields (L2P)."""
    kappa = c2 / c1
    for t in prange(leaves.shape[0]):
        A = leaves[t]
        Fr = np.empty((nh, _NF))
        Fi = np.empty((nh, _NF))
        _leaf_expansions(loc[A], p, nh, Fr, Fi)
        R = np.empty(nh, np.complex128)
        WR = np.empty((nh, _NB))
        WI = np.empty((nh, _NB))
        V = np.empty((_NF, _NB))
        fld = np.empty(12)
        grd = np.empty((3, 12))
        i0 = start[A]
        acc = _ff.near_rows(tgt, src, rng, offsets[t], offsets[t + 1], i0, end[A], kappa, a2)
        for j0 in range(i0, end[A], _NB):
            nb = min(_NB, end[A] - j0)
            _l2p_block(tgt, j0, nb, centre[A, 0], centre[A, 1], centre[A, 2], inv_s, Fr, Fi,
                       p, nh, R, WR, WI, V)
            for k in range(nb):
                i = j0 + k
                ac = acc[i - i0]
                e_near = finish_grad(tgt, i, kappa, c1, (ac[0], ac[1], ac[2], ac[3], ac[4],
                                                         ac[5], ac[6], ac[7], ac[8], ac[9],
                                                         ac[10]), gx, gxi)
                _fields(V, k, tgt[0, i] - centre[A, 0], tgt[1, i] - centre[A, 1],
                        tgt[2, i] - centre[A, 2], inv_s, fld, grd)
                erow[i] = e_near + _ff.far_contraction(tgt, i, c1, c2, fld, grd, gx, gxi)


@njit(parallel=True, **_JIT)
def _stress_near_and_far(leaves, offsets, rng, start, end, centre, pts, src, c1, c2, a2, inv_s,
                         p, nh, loc, out):  # pragma: no cover - compiled
    """Stress at the (sorted) points, as :func:`.farfield._stress_near_and_far`:
    sigma_ab = c1 (eps_ima d_i Phi_bm + eps_imb d_i Phi_am)
    + c2 (d_a Psi_b - delta_ab d_k Psi_k)."""
    k = c1 / c2
    k2 = 2.0 * k
    k3 = 3.0 * a2 * k
    for t in prange(leaves.shape[0]):
        A = leaves[t]
        Fr = np.empty((nh, _NF))
        Fi = np.empty((nh, _NF))
        _leaf_expansions(loc[A], p, nh, Fr, Fi)
        R = np.empty(nh, np.complex128)
        WR = np.empty((nh, _NB))
        WI = np.empty((nh, _NB))
        V = np.empty((_NF, _NB))
        fld = np.empty(12)
        grd = np.empty((3, 12))
        sg = np.empty((3, 3))
        for j0 in range(start[A], end[A], _NB):
            nb = min(_NB, end[A] - j0)
            _l2p_block(pts, j0, nb, centre[A, 0], centre[A, 1], centre[A, 2], inv_s, Fr, Fi,
                       p, nh, R, WR, WI, V)
            for kk in range(nb):
                i = j0 + kk
                acc = _ff.near_stress(pts, i, src, rng, offsets[t], offsets[t + 1], k2, k3, a2)
                _fields(V, kk, pts[0, i] - centre[A, 0], pts[1, i] - centre[A, 1],
                        pts[2, i] - centre[A, 2], inv_s, fld, grd)
                _ff.far_stress(grd, acc, c1, c2, sg, out, i)


class _Expansions:
    """The tree of a cloud (Morton order) with the harmonic local expansions of its far field."""

    def __init__(self, x, b, xi, a, params: LaplaceParams, stats: dict | None):
        p, theta, leaf_size, direct_pairs, gap = params
        t0 = time.perf_counter()
        c0 = time.process_time()
        nh = (p + 1) * (p + 2) // 2
        lo = x.min(axis=0)
        ext = float((x.max(axis=0) - lo).max())
        size = ext * (1.0 + 1e-9) if ext > 0 else 1.0
        codes = _ff._morton(x, lo, size)
        order = np.argsort(codes, kind="stable")
        codes = codes[order]
        xs, bs, ts = x[order], b[order], xi[order]
        start, end, level, child0, nchild, centre, radius = _ff._build_tree(
            codes, np.ascontiguousarray(xs), lo, size, leaf_size)
        nn = start.shape[0]
        m2l, p2p = _ff._walk(start, end, child0, nchild, centre, radius, theta, direct_pairs,
                             gap * a)
        t1 = time.perf_counter()
        c1 = time.process_time()
        loc = np.zeros((nn, nh, _NS), np.complex128)
        # expansions in units of a (see _fields): centres, radii, positions / a, a -> 1
        scale = a if a > 0.0 else 1.0
        self.inv_s = 1.0 / scale
        if m2l.shape[0]:
            q = _ff.strengths(bs, ts)
            cs, rs = centre / scale, radius / scale
            mom = np.zeros((nn, nh, _NS), np.complex128)
            _p2m(start, end, nchild, cs, np.ascontiguousarray(xs / scale), q, (a / scale) ** 2,
                 p, nh, mom)
            ph = [time.process_time()]
            for lv in range(int(level.max()) - 1, -1, -1):
                nodes = np.flatnonzero((level == lv) & (nchild > 0))
                _m2m(nodes, child0, nchild, cs, p, nh, mom)
            ph.append(time.process_time())
            tg, off, sr = _ff._group(m2l, nn, balance=True)
            mre, mim = _split_moments(mom)
            del mom
            _m2l(tg, off, sr, cs, rs, theta, p, nh, mre, mim, loc)
            del mre, mim
            ph.append(time.process_time())
            for lv in range(int(level.max())):
                nodes = np.flatnonzero((level == lv) & (nchild > 0))
                _l2l(nodes, child0, nchild, cs, p, nh, loc)
        t2 = time.perf_counter()
        c2 = time.process_time()
        if m2l.shape[0]:
            ph.append(c2)
            self.phases = dict(cpu_p2m=ph[0] - c1, cpu_m2m=ph[1] - ph[0], cpu_m2l=ph[2] - ph[1],
                               cpu_l2l=ph[3] - ph[2])
        else:
            self.phases = {}
        tg, off, sr = _ff._group(p2p, nn)
        assert tg.shape[0] == int(np.count_nonzero(nchild == 0))
        self.leaves, self.ranges, self.range_offsets = _ff._balanced_leaves(
            tg, *_ff._merged_ranges(tg, off, sr, start, end), start, end)
        self.order, self.xs, self.bs, self.ts = order, xs, bs, ts
        self.start, self.end, self.centre, self.loc = start, end, centre, loc
        self.p, self.nh = p, nh
        if stats is not None:
            near = int(np.sum((end[p2p[:, 0]] - start[p2p[:, 0]])
                              * (end[p2p[:, 1]] - start[p2p[:, 1]])))
            stats.update(nodes=nn, leaves=int(tg.shape[0]), m2l=int(m2l.shape[0]),
                         p2p=int(p2p.shape[0]), near_pairs=near, order=p, theta=theta,
                         gap=gap * a, t_tree=t1 - t0, t_far=t2 - t1, cpu_tree=c1 - c0,
                         cpu_far=c2 - c1,
                         expansion_bytes=2 * loc.nbytes if m2l.shape[0] else loc.nbytes,
                         **self.phases)

    def unsort(self, arr: np.ndarray) -> np.ndarray:
        return _ff.unsort(self.order, arr)


def laplace_energy_and_gradients(x: np.ndarray, b: np.ndarray, xi: np.ndarray, c1: float,
                                 c2: float, a: float, params: LaplaceParams,
                                 stats: dict | None = None):
    """E, dE/dx, dE/dxi of the monopole cloud, far field by harmonic expansions (module doc).

    ``stats``, if given, receives the tree's size, interaction counts and phase times."""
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
                  c2, a * a, T.inv_s, T.p, T.nh, T.loc, gx, gxi, erow)
    if stats is not None:
        stats["t_near"] = time.perf_counter() - t0
        stats["cpu_near"] = time.process_time() - c0
    return 0.5 * float(erow.sum()), T.unsort(gx), T.unsort(gxi)


def laplace_stress(points: np.ndarray, x: np.ndarray, b: np.ndarray, xi: np.ndarray, c1: float,
                   c2: float, a: float, params: LaplaceParams,
                   stats: dict | None = None) -> np.ndarray:
    """Stress (P, 3, 3) of the cloud at ``points`` (points as monopoles of zero strength)."""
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
                         a * a, T.inv_s, T.p, T.nh, T.loc, out)
    out = T.unsort(out)
    return out if same else out[x.shape[0]:]


class HarmonicTreeKernel:
    """The pair kernel (protocol of :class:`.elasticity.PairKernel`) of the split far field:
    harmonic expansions beyond the gap, the exact kernel on the near list.

    ``tolerance`` in (0, 1) is the rms error of the forces relative to the direct sum; it sets
    the degree, the opening angle and the gap (:func:`laplace_parameters`).  ``params`` needs
    only the attributes ``c1``, ``c2`` and ``a`` (an :class:`.elasticity.ElasticParams`).
    """

    name = "harmonic"

    def __init__(self, tolerance: float = 1e-6) -> None:
        self.tolerance = float(tolerance)
        self.params = laplace_parameters(self.tolerance)

    def energy(self, x, b, xi, params) -> float:
        return laplace_energy_and_gradients(x, b, xi, params.c1, params.c2, params.a,
                                            self.params)[0]

    def energy_and_gradients(self, x, b, xi, params):
        return laplace_energy_and_gradients(x, b, xi, params.c1, params.c2, params.a,
                                            self.params)

    def stress_at(self, points, x, b, xi, params) -> np.ndarray:
        return laplace_stress(points, x, b, xi, params.c1, params.c2, params.a, self.params)
