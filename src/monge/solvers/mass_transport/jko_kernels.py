"""Fused numba kernels of the discrete JKO functional
(:class:`~monge.solvers.mass_transport.jko_functional.JKOFunctional`; docs/theory.md §3.6):
the map's fields at the points, the gradient with the Hessian's diagonal, and the Hessian-vector
product, each one pass over the shape functions' CSR entries (p, a) with k in
[indptr[p], indptr[p+1]).

Why fused kernels and not an assembled Hessian: with LME supports (95 nodes a point in 3D at
γ = 1.8) two nodes couple whenever they share a point, so the nodal Hessian has 290 nodes a row
at h = 0.25 (40 % of the 729 nodes; 427 at h = 0.125), 3 × 3 blocks each. Assembling it costs
Σ_p (nodes a point)² d² = 2.6e8 products at h = 0.25, against 7e6 for one matrix-free product
(a step takes 14), and a sparse factorisation of it fills in. The Hessian is Bᵀ D B with B the
(point, ∇φ-entry) ← (node, component) gradient operator and D block-diagonal per point, so one
product is a gather of d∇φ at the point, a d × d product there, and a scatter back over the
same entries, which are still in cache.

The unknowns are component-major, z[i n + a] = u_a[i], as in the functional. The scatters add
to the nodes in the order of the points (the order of scipy's transposed product), so the
numbers agree with the sparse-matrix form to round-off (tests/unit/mass_transport/
test_implicit_speed.py). The Hessian products may fuse a·b + c into one FMA (fastmath
"contract" only, no reassociation: 9 % faster on AMD EPYC), which moves them by an ulp: they only
steer the linear solve. The fields and the gradient do not, so that they stay the sparse form's
numbers: the potential's gradient is a central difference of step 1e-5, which turns an ulp of
the positions into 1e-11 of the gradient.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from monge.core.transport import adjugate3


@nb.njit(cache=True)
def fields(indptr, indices, values, grads, z, n, d, disp, F):
    """disp[p] = Σ_a N_a(x_p) u_a and F[p] = I + Σ_a u_a ⊗ ∇N_a(x_p) (∇φ at the point)."""
    for p in range(indptr.shape[0] - 1):
        for i in range(d):
            disp[p, i] = 0.0
            for q in range(d):
                F[p, i, q] = 1.0 if i == q else 0.0
        for k in range(indptr[p], indptr[p + 1]):
            a = indices[k]
            for i in range(d):
                u = z[i * n + a]
                disp[p, i] += values[k] * u
                for q in range(d):
                    F[p, i, q] += grads[k, q] * u


@nb.njit(cache=True)
def gradient_and_diagonal(indptr, indices, values, grads, w, kappa, Finv, S, sV, hV, n, d,
                          g, diag):
    """Add to g the nodal forces Σ_p Σ_q ∂_q N_a(x_p) S[p, q, i] + N_a(x_p) sV[p, i] and to diag
    the Hessian's diagonal κ w_p (Σ_{q≠i} (∂_q N_a)² + ((∇φ_p⁻ᵀ ∇N_a)_i)²) + w_p ∂²_ii V N_a²
    (the terms of d²(−log det ∇φ) = tr(∇φ⁻¹ d∇φ ∇φ⁻¹ d∇φ), of the skew term and of the
    potential). sV and hV have no rows when there is no potential."""
    has_v = sV.shape[0] > 0
    b = np.empty(d)
    for p in range(indptr.shape[0] - 1):
        wk = kappa * w[p]
        for k in range(indptr[p], indptr[p + 1]):
            a = indices[k]
            for i in range(d):
                b[i] = 0.0
                for j in range(d):
                    b[i] += Finv[p, j, i] * grads[k, j]
            for i in range(d):
                acc = 0.0
                off = 0.0  # Σ_{q≠i} (∂_q N_a)², summed, not |∇N_a|² − (∂_i N_a)² (cancellation)
                for q in range(d):
                    acc += grads[k, q] * S[p, q, i]
                    if q != i:
                        off += grads[k, q] * grads[k, q]
                dg = wk * (off + b[i] * b[i])
                if has_v:
                    acc += values[k] * sV[p, i]
                    dg += w[p] * hV[p, i, i] * values[k] * values[k]
                g[i * n + a] += acc
                diag[i * n + a] += dg


@nb.njit(cache=True, fastmath={"contract"})
def hessp(indptr, indices, values, grads, w, kappa, Finv, hV, v, n, d, out):
    """Add ∇²F v (without the lumped transport cost) to out: at each point the variation
    d∇φ = Σ_a v_a ⊗ ∇N_a and δy = Σ_a N_a v_a, the stress variation
    M = κ w_p (∇φ⁻¹ d∇φ ∇φ⁻¹ + d∇φᵀ − d∇φ)ᵀ (entropy and skew term) and m = w_p ∇²V δy, then
    out[i n + a] += Σ_q ∂_q N_a M[q, i] + N_a m[i]."""
    has_v = hV.shape[0] > 0
    dF = np.empty((d, d))
    T = np.empty((d, d))
    M = np.empty((d, d))
    dy = np.empty(d)
    m = np.empty(d)
    for p in range(indptr.shape[0] - 1):
        s, e = indptr[p], indptr[p + 1]
        for i in range(d):
            dy[i] = 0.0
            for q in range(d):
                dF[i, q] = 0.0
        for k in range(s, e):
            a = indices[k]
            for i in range(d):
                u = v[i * n + a]
                dy[i] += values[k] * u
                for q in range(d):
                    dF[i, q] += grads[k, q] * u
        for i in range(d):  # T = ∇φ⁻¹ d∇φ
            for j in range(d):
                acc = 0.0
                for l in range(d):  # noqa: E741
                    acc += Finv[p, i, l] * dF[l, j]
                T[i, j] = acc
        wk = kappa * w[p]
        for q in range(d):  # M[q, i] = κ w ((T ∇φ⁻¹)[q, i] + d∇φ[i, q] − d∇φ[q, i])
            for i in range(d):
                acc = 0.0
                for l in range(d):  # noqa: E741
                    acc += T[q, l] * Finv[p, l, i]
                M[q, i] = wk * (acc + dF[i, q] - dF[q, i])
        if has_v:
            for i in range(d):
                acc = 0.0
                for j in range(d):
                    acc += hV[p, i, j] * dy[j]
                m[i] = w[p] * acc
        for k in range(s, e):
            a = indices[k]
            for i in range(d):
                acc = 0.0
                for q in range(d):
                    acc += grads[k, q] * M[q, i]
                if has_v:
                    acc += values[k] * m[i]
                out[i * n + a] += acc


@nb.njit(cache=True, fastmath={"contract"})
def hessp3(indptr, indices, values, grads, w, kappa, Finv, hV, v, n, out):
    """:func:`hessp` for d = 3, unrolled (the generic loops over d do not unroll: 2× slower)."""
    un = np.uint64(n)  # unsigned indices: no negative-index wraparound (10 %)
    un2 = un + un
    has_v = hV.shape[0] > 0
    for p in range(indptr.shape[0] - 1):
        s, e = indptr[p], indptr[p + 1]
        d00 = d01 = d02 = d10 = d11 = d12 = d20 = d21 = d22 = 0.0
        y0 = y1 = y2 = 0.0
        for k in range(s, e):
            a = np.uint64(indices[k])
            g0, g1, g2 = grads[k, 0], grads[k, 1], grads[k, 2]
            u0, u1, u2 = v[a], v[un + a], v[un2 + a]
            d00 += g0 * u0
            d01 += g1 * u0
            d02 += g2 * u0
            d10 += g0 * u1
            d11 += g1 * u1
            d12 += g2 * u1
            d20 += g0 * u2
            d21 += g1 * u2
            d22 += g2 * u2
            if has_v:
                N = values[k]
                y0 += N * u0
                y1 += N * u1
                y2 += N * u2
        f = Finv[p]
        # T = ∇φ⁻¹ d∇φ
        t00 = f[0, 0] * d00 + f[0, 1] * d10 + f[0, 2] * d20
        t01 = f[0, 0] * d01 + f[0, 1] * d11 + f[0, 2] * d21
        t02 = f[0, 0] * d02 + f[0, 1] * d12 + f[0, 2] * d22
        t10 = f[1, 0] * d00 + f[1, 1] * d10 + f[1, 2] * d20
        t11 = f[1, 0] * d01 + f[1, 1] * d11 + f[1, 2] * d21
        t12 = f[1, 0] * d02 + f[1, 1] * d12 + f[1, 2] * d22
        t20 = f[2, 0] * d00 + f[2, 1] * d10 + f[2, 2] * d20
        t21 = f[2, 0] * d01 + f[2, 1] * d11 + f[2, 2] * d21
        t22 = f[2, 0] * d02 + f[2, 1] * d12 + f[2, 2] * d22
        wk = kappa * w[p]
        # M[q, i] = κ w ((T ∇φ⁻¹)[q, i] + d∇φ[i, q] − d∇φ[q, i])
        m00 = wk * (t00 * f[0, 0] + t01 * f[1, 0] + t02 * f[2, 0])
        m01 = wk * (t00 * f[0, 1] + t01 * f[1, 1] + t02 * f[2, 1] + d10 - d01)
        m02 = wk * (t00 * f[0, 2] + t01 * f[1, 2] + t02 * f[2, 2] + d20 - d02)
        m10 = wk * (t10 * f[0, 0] + t11 * f[1, 0] + t12 * f[2, 0] + d01 - d10)
        m11 = wk * (t10 * f[0, 1] + t11 * f[1, 1] + t12 * f[2, 1])
        m12 = wk * (t10 * f[0, 2] + t11 * f[1, 2] + t12 * f[2, 2] + d21 - d12)
        m20 = wk * (t20 * f[0, 0] + t21 * f[1, 0] + t22 * f[2, 0] + d02 - d20)
        m21 = wk * (t20 * f[0, 1] + t21 * f[1, 1] + t22 * f[2, 1] + d12 - d21)
        m22 = wk * (t20 * f[0, 2] + t21 * f[1, 2] + t22 * f[2, 2])
        n0 = n1 = n2 = 0.0
        if has_v:
            h = hV[p]
            n0 = w[p] * (h[0, 0] * y0 + h[0, 1] * y1 + h[0, 2] * y2)
            n1 = w[p] * (h[1, 0] * y0 + h[1, 1] * y1 + h[1, 2] * y2)
            n2 = w[p] * (h[2, 0] * y0 + h[2, 1] * y1 + h[2, 2] * y2)
        for k in range(s, e):
            a = np.uint64(indices[k])
            g0, g1, g2 = grads[k, 0], grads[k, 1], grads[k, 2]
            N = values[k]
            out[a] += g0 * m00 + g1 * m10 + g2 * m20 + N * n0
            out[un + a] += g0 * m01 + g1 * m11 + g2 * m21 + N * n1
            out[un2 + a] += g0 * m02 + g1 * m12 + g2 * m22 + N * n2


@nb.njit(cache=True)
def fields3(indptr, indices, values, grads, z, n, disp, F):
    """:func:`fields` for d = 3, unrolled."""
    un = np.uint64(n)  # unsigned indices: no negative-index wraparound (10 %)
    un2 = un + un
    for p in range(indptr.shape[0] - 1):
        f00 = f11 = f22 = 1.0
        f01 = f02 = f10 = f12 = f20 = f21 = 0.0
        y0 = y1 = y2 = 0.0
        for k in range(indptr[p], indptr[p + 1]):
            a = np.uint64(indices[k])
            g0, g1, g2 = grads[k, 0], grads[k, 1], grads[k, 2]
            u0, u1, u2 = z[a], z[un + a], z[un2 + a]
            N = values[k]
            y0 += N * u0
            y1 += N * u1
            y2 += N * u2
            f00 += g0 * u0
            f01 += g1 * u0
            f02 += g2 * u0
            f10 += g0 * u1
            f11 += g1 * u1
            f12 += g2 * u1
            f20 += g0 * u2
            f21 += g1 * u2
            f22 += g2 * u2
        disp[p, 0], disp[p, 1], disp[p, 2] = y0, y1, y2
        F[p, 0, 0], F[p, 0, 1], F[p, 0, 2] = f00, f01, f02
        F[p, 1, 0], F[p, 1, 1], F[p, 1, 2] = f10, f11, f12
        F[p, 2, 0], F[p, 2, 1], F[p, 2, 2] = f20, f21, f22


@nb.njit(cache=True)
def gradient_and_diagonal3(indptr, indices, values, grads, w, kappa, Finv, S, sV, hV, n, g,
                           diag):
    """:func:`gradient_and_diagonal` for d = 3, unrolled."""
    un = np.uint64(n)  # unsigned indices: no negative-index wraparound (10 %)
    un2 = un + un
    has_v = sV.shape[0] > 0
    for p in range(indptr.shape[0] - 1):
        wk = kappa * w[p]
        f = Finv[p]
        s = S[p]
        v0 = v1 = v2 = h0 = h1 = h2 = 0.0
        if has_v:
            v0, v1, v2 = sV[p, 0], sV[p, 1], sV[p, 2]
            h0, h1, h2 = w[p] * hV[p, 0, 0], w[p] * hV[p, 1, 1], w[p] * hV[p, 2, 2]
        for k in range(indptr[p], indptr[p + 1]):
            a = np.uint64(indices[k])
            g0, g1, g2 = grads[k, 0], grads[k, 1], grads[k, 2]
            N = values[k]
            b0 = f[0, 0] * g0 + f[1, 0] * g1 + f[2, 0] * g2
            b1 = f[0, 1] * g0 + f[1, 1] * g1 + f[2, 1] * g2
            b2 = f[0, 2] * g0 + f[1, 2] * g1 + f[2, 2] * g2
            g[a] += g0 * s[0, 0] + g1 * s[1, 0] + g2 * s[2, 0] + N * v0
            g[un + a] += g0 * s[0, 1] + g1 * s[1, 1] + g2 * s[2, 1] + N * v1
            g[un2 + a] += g0 * s[0, 2] + g1 * s[1, 2] + g2 * s[2, 2] + N * v2
            diag[a] += wk * (g1 * g1 + g2 * g2 + b0 * b0) + h0 * N * N
            diag[un + a] += wk * (g0 * g0 + g2 * g2 + b1 * b1) + h1 * N * N
            diag[un2 + a] += wk * (g0 * g0 + g1 * g1 + b2 * b2) + h2 * N * N


@nb.njit(cache=True)
def inverse3(F, J, Finv):
    """∇φ⁻¹ = adj ∇φ / det ∇φ per point (J = det ∇φ > 0, from the same F)."""
    for p in range(F.shape[0]):
        f = F[p]
        r = 1.0 / J[p]
        adj = adjugate3(f[0, 0], f[0, 1], f[0, 2], f[1, 0], f[1, 1], f[1, 2], f[2, 0], f[2, 1],
                        f[2, 2])
        for k in range(9):
            Finv[p, k // 3, k % 3] = adj[k] * r


@nb.njit(cache=True)
def gradient3(indptr, indices, values, grads, S, sV, n, g):
    """The gradient part of :func:`gradient_and_diagonal3` alone (the same sums, in the same
    order), for the Newton iterations that keep the preconditioner's diagonal."""
    un = np.uint64(n)  # unsigned indices: no negative-index wraparound (10 %)
    un2 = un + un
    has_v = sV.shape[0] > 0
    for p in range(indptr.shape[0] - 1):
        s = S[p]
        v0 = v1 = v2 = 0.0
        if has_v:
            v0, v1, v2 = sV[p, 0], sV[p, 1], sV[p, 2]
        for k in range(indptr[p], indptr[p + 1]):
            a = np.uint64(indices[k])
            g0, g1, g2 = grads[k, 0], grads[k, 1], grads[k, 2]
            N = values[k]
            g[a] += g0 * s[0, 0] + g1 * s[1, 0] + g2 * s[2, 0] + N * v0
            g[un + a] += g0 * s[0, 1] + g1 * s[1, 1] + g2 * s[2, 1] + N * v1
            g[un2 + a] += g0 * s[0, 2] + g1 * s[1, 2] + g2 * s[2, 2] + N * v2
