"""The discrete JKO functional of one implicit step (docs/theory.md §3.6, (3.6)):

    F(u) = Σ_a m_a |u_a|²/(2Δt) − κ Σ_p w_p log det ∇φ_p + Σ_p w_p V(φ(x_p), t + Δt)
           + κ Σ_p w_p |skew ∇φ_p|² + Σ_a ℓ_a·u_a,

φ(x) = x + Σ_a N_a(x) u_a: the JKO step ½ d_W²(ρ_k, ρ)/Δt + ∫ κ ρ log ρ + ∫ ρ V (Jordan,
Kinderlehrer & Otto, Physica D 107 (1997) 265, SIAM J. Math. Anal. 29 (1998) 1; docs/theory.md
(3.3)) with the transport cost lumped on the nodes and ρ(φ(x_p)) = w_p/(V_p det ∇φ_p). Its
minimiser is :func:`monge.solvers.mass_transport.implicit.jko_displacement`.

:class:`JKOFunctional` evaluates it by the fused kernels of
:mod:`~monge.solvers.mass_transport.jko_kernels`; :class:`SparseJKOFunctional` is the same
functional by scipy.sparse products (the form before the kernels, about 10× slower in 3D),
kept as the reference the kernels are tested against and for
``benchmarks/bench_implicit_jko.py``.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import cached_property, partial

import numpy as np

from monge.core.shape import compacted
from monge.core.transport import scatter
from monge.expr import Expression
from monge.solvers.mass_transport import jko_kernels
from monge.solvers.mass_transport.explicit import weights
from monge.solvers.mass_transport.state import Model, State


class JKOFunctional:
    """The discrete JKO functional of one step, with its exact gradient, Hessian-vector product
    and Hessian diagonal.

    The unknowns are the nodal displacements in component-major order, z[i n + a] = u_a[i]. The
    step's (old) shape functions are frozen over the step; every evaluation is one fused pass
    over their CSR entries (:mod:`~monge.solvers.mass_transport.jko_kernels`): the Newton
    iteration evaluates the functional many times per step."""

    def __init__(self, model: Model, state: State, dt: float):
        # The Verlet rows' candidates outside the support are exact zeros in every sum: the
        # Newton and PCG iterations sweep the rows some 25 times a step, so they are dropped
        # once (20-28 % of the entries of the 3D Fokker-Planck benchmark).
        sf = compacted(state.sf)
        n, d = state.nodes.shape
        self.n, self.d, self.P, self.dt = n, d, sf.n_points, dt
        self.sf = sf
        self.w = weights(model, state.mass)
        self.kappa = model.kappa
        self.V = model.case.physics.potential
        self.t1 = state.t + dt
        self.points = state.points
        self.cost = np.tile(state.node_mass, d) / dt  # the lumped transport cost's Hessian
        # The explicit step's quadrature correction (explicit.nodal_fields) as a load on the
        # nodes, ℓ_a = κ ρ̂_a s_a, s_a = Σ_p V_p ∇N_a(x_p), frozen over the step. It vanishes in
        # the continuum (∫ ∇N_a = 0 for interior nodes; on wall nodes the wall reacts it) and
        # removes the error of the one-point quadrature: a uniform density is an exact
        # equilibrium. Without it the quadrature creates volume: a nodal motion u changes
        # Σ_p V_p det ∇φ_p by Σ_a s_a·u_a ≠ 0 though the box is fixed, and the entropy
        # −κ Σ_p w_p log det ∇φ_p rewards that. Beyond κΔt/h² ≈ 5 this mode takes over (1D
        # Fokker–Planck: the carried volumes outgrow the box by 7% within a few steps and the
        # density turns rough); with the load they stay within 0.4% of it.
        vol_a = self._nodal_sum(state.volume)
        rho_a = np.where(vol_a > 0, state.node_mass / np.where(vol_a > 0, vol_a, 1.0), 0.0)
        self.load = (self.kappa * rho_a[:, None] * state.wall_normals).T.ravel()
        self._last = None  # (z, fields(z)) of the last evaluation

    @cached_property
    def rows(self) -> np.ndarray:
        """The point of each CSR entry (the sparse reference's component sums)."""
        return np.repeat(np.arange(self.P), np.diff(self.sf.indptr))

    def _nodal_sum(self, x: np.ndarray) -> np.ndarray:
        """Σ_p N_a(x_p) x_p, per node (the core's chunked scatter: a third of bincount's time)."""
        return scatter(self.sf, x)

    def fields(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Displacement φ(x_p) − x_p, ∇φ(x_p) and det ∇φ(x_p) of the map for the unknowns z.
        The last one is kept: the Newton iteration asks for the derivatives at the point its
        line search has just evaluated."""
        if self._last is not None and np.array_equal(self._last[0], z):
            return self._last[1]
        sf = self.sf
        disp = np.empty((self.P, self.d))
        F = np.empty((self.P, self.d, self.d))
        if not np.any(z):  # the warm start's comparison point: φ = id, exactly as the kernel
            disp[:] = 0.0
            F[:] = np.eye(self.d)
            self._last = (z.copy(), (disp, F, np.ones(self.P)))
            return self._last[1]
        z = np.ascontiguousarray(z, dtype=float)
        if self.d == 3:
            jko_kernels.fields3(sf.indptr, sf.indices, sf.values, sf.gradients, z, self.n, disp,
                                F)
        else:
            jko_kernels.fields(sf.indptr, sf.indices, sf.values, sf.gradients, z, self.n,
                               self.d, disp, F)
        self._last = (z.copy(), (disp, F, det(F)))
        return self._last[1]

    def value(self, z: np.ndarray) -> float:
        """F(z); +inf outside the set det ∇φ > 0 where it is defined."""
        disp, F, J = self.fields(z)
        if not np.all(J > 0):
            return np.inf
        return self._value(z, disp, F, J)

    def _value(self, z, disp, F, J) -> float:
        f = 0.5 * float(np.sum(self.cost * z * z)) + float(self.load @ z)
        f -= self.kappa * float(np.sum(self.w * np.log(J)))
        if self.d > 1:
            W = 0.5 * (F - F.transpose(0, 2, 1))
            f += self.kappa * float(np.sum(self.w * np.sum(W * W, axis=(1, 2))))
        if self.V is not None:
            f += float(np.sum(self.w * self.V(self.points + disp, self.t1)))
        return f

    def derivatives(self, z: np.ndarray, diagonal: bool = True
                    ) -> tuple[float, np.ndarray, Callable[[np.ndarray], np.ndarray],
                               np.ndarray | None]:
        """F, ∇F, the product v ↦ ∇²F v and the diagonal of ∇²F at z (det ∇φ > 0 there). With
        ``diagonal=False`` the diagonal may be left out (None; in 3D, where that saves about half
        of the gradient's pass)."""
        disp, F, J = self.fields(z)
        f = self._value(z, disp, F, J)
        Finv = self._inverse(F, J)
        gV = hV = None
        if self.V is not None:
            gV, hV = self._potential_derivatives(self.points + disp)
        if not diagonal and self.d == 3 and type(self) is JKOFunctional:
            g, diag = self._gradient(z, F, Finv, gV), None
        else:
            g, diag = self._gradient_and_diagonal(z, F, Finv, gV, hV)
        return f, g, partial(self._hessp, Finv, hV), diag

    def _inverse(self, F: np.ndarray, J: np.ndarray) -> np.ndarray:
        if self.d != 3:
            return np.linalg.inv(F)
        Finv = np.empty_like(F)
        jko_kernels.inverse3(F, J, Finv)
        return Finv

    def _potential_derivatives(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """∇V(y) and ∇²V(y): ``V.gradient`` and :func:`potential_hessian`, the same numbers
        from one evaluation of V (an :class:`~monge.expr.Expression`) on all (2d + 1) 2d stencil
        points stacked, instead of one call per stencil point (42 in 3D)."""
        V, t = self.V, self.t1
        if not (isinstance(V, Expression) and type(V).gradient is Expression.gradient
                and not V.is_constant and y.shape[0]):
            return V.gradient(y, t), potential_hessian(V, y, t)
        n, d = y.shape
        step = 1e-4 * max(1.0, float(np.max(np.abs(y))))  # potential_hessian's step
        # the points whose gradients are taken: y, then y ± step e_j
        bases = np.repeat(y[None], 2 * d + 1, axis=0)
        for j in range(d):
            bases[1 + 2 * j, :, j] += step
            bases[2 + 2 * j, :, j] -= step
        # Expression.gradient's step at each of them, then its stencil b ± hstep e_k
        hstep = 1e-5 * np.maximum(1.0, np.abs(bases).max(axis=(1, 2)))
        grads = np.empty((2 * d + 1, n, d))
        chunk = max(1, 2**20 // (2 * d * d * (2 * d + 1)))  # ≤ 8 MiB of stencil at a time
        for lo in range(0, n, chunk):
            part = bases[:, lo:lo + chunk]
            m = part.shape[1]
            stencil = np.repeat(part[:, None], 2 * d, axis=1)
            for k in range(d):
                stencil[:, 2 * k, :, k] += hstep[:, None]
                stencil[:, 2 * k + 1, :, k] -= hstep[:, None]
            vals = V(stencil.reshape(-1, d), t).reshape(2 * d + 1, 2 * d, m)
            grads[:, lo:lo + m] = ((vals[:, 0::2] - vals[:, 1::2])
                                   / (2.0 * hstep[:, None, None])).transpose(0, 2, 1)
        H = np.empty((n, d, d))
        for j in range(d):
            H[:, :, j] = (grads[1 + 2 * j] - grads[2 + 2 * j]) / (2 * step)
        return grads[0], 0.5 * (H + H.transpose(0, 2, 1))

    def _gradient_and_diagonal(self, z, F, Finv, gV, hV) -> tuple[np.ndarray, np.ndarray]:
        """∇F and the diagonal of ∇²F: at each point the stress κ w_p (−∇φ⁻ᵀ + 2 skew ∇φ)
        (∂/∂∇φ of −κ log det ∇φ + κ |skew ∇φ|²; Jacobi's formula) and the force w_p ∇V,
        scattered to the nodes by ∇N_a and N_a."""
        sf, w, kappa = self.sf, self.w, self.kappa
        S, sV = self._stresses(F, Finv, gV)
        hV = hV if hV is not None else np.empty((0, self.d, self.d))
        g = self.cost * z + self.load
        diag = self.cost.copy()
        args = (sf.indptr, sf.indices, sf.values, sf.gradients, w, kappa,
                np.ascontiguousarray(Finv), S, sV, np.ascontiguousarray(hV), self.n)
        if self.d == 3:
            jko_kernels.gradient_and_diagonal3(*args, g, diag)
        else:
            jko_kernels.gradient_and_diagonal(*args, self.d, g, diag)
        return g, diag

    def _stresses(self, F, Finv, gV) -> tuple[np.ndarray, np.ndarray]:
        """S[p, q, i], the factor of ∂_q N_a in the i-th component of the nodal force, and
        w_p ∇V (no rows without a potential)."""
        S = (self.kappa * self.w)[:, None, None] * (F.transpose(0, 2, 1) - F - Finv)
        sV = self.w[:, None] * gV if gV is not None else np.empty((0, self.d))
        return S, np.ascontiguousarray(sV)

    def _gradient(self, z, F, Finv, gV) -> np.ndarray:
        """∇F alone (d = 3), the same sums as :meth:`_gradient_and_diagonal`."""
        sf = self.sf
        S, sV = self._stresses(F, Finv, gV)
        g = self.cost * z + self.load
        jko_kernels.gradient3(sf.indptr, sf.indices, sf.values, sf.gradients, S, sV, self.n, g)
        return g

    def _hessp(self, Finv: np.ndarray, hV: np.ndarray | None, v: np.ndarray) -> np.ndarray:
        """∇²F v at the point where ∇φ⁻¹ = ``Finv`` and ∇²V = ``hV``."""
        sf = self.sf
        out = self.cost * v
        args = (sf.indptr, sf.indices, sf.values, sf.gradients, self.w, self.kappa, Finv,
                hV if hV is not None else np.empty((0, self.d, self.d)),
                np.ascontiguousarray(v, dtype=float), self.n)
        if self.d == 3:
            jko_kernels.hessp3(*args, out)
        else:
            jko_kernels.hessp(*args, self.d, out)
        return out


class SparseJKOFunctional(JKOFunctional):
    """:class:`JKOFunctional` by scipy.sparse products: the interpolation and gradient operators
    N_pa = N_a(x_p) and G^q_pa = ∂_q N_a(x_p) assembled once, an evaluation a few sparse
    products and numpy operations on (P, d, d) arrays. The reference of the fused kernels (same
    numbers to round-off), about 10× slower in 3D (docs/performance.md, implicit step)."""

    def __init__(self, model: Model, state: State, dt: float):
        import scipy.sparse as sp

        sf = state.sf
        n, d = state.nodes.shape
        self.N = sf.matrix()
        self.NT = self.N.T.tocsr()
        self.G = [sp.csr_matrix((sf.gradients[:, q], sf.indices, sf.indptr),
                                shape=(sf.n_points, n)) for q in range(d)]
        self.GT = [G.T.tocsr() for G in self.G]
        super().__init__(model, state, dt)

    def _nodal_sum(self, x: np.ndarray) -> np.ndarray:
        return self.NT @ x

    def _inverse(self, F: np.ndarray, J: np.ndarray) -> np.ndarray:
        return np.linalg.inv(F)

    def _potential_derivatives(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.V.gradient(y, self.t1), potential_hessian(self.V, y, self.t1)

    def fields(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Displacement φ(x_p) − x_p, ∇φ(x_p) and det ∇φ(x_p) of the map for the unknowns z."""
        U = z.reshape(self.d, self.n).T
        disp = self.N @ U
        F = np.empty((self.P, self.d, self.d))
        for q in range(self.d):
            F[:, :, q] = self.G[q] @ U
        F[:, np.arange(self.d), np.arange(self.d)] += 1.0
        return disp, F, det(F)

    def _gradient_and_diagonal(self, z, F, Finv, gV, hV) -> tuple[np.ndarray, np.ndarray]:
        """∇F and the diagonal of ∇²F, component by component."""
        d, n, w, kappa = self.d, self.n, self.w, self.kappa
        idx, vals, grads, rows = self.sf.indices, self.sf.values, self.sf.gradients, self.rows
        skew2 = kappa * (F - F.transpose(0, 2, 1))  # ∂/∂∇φ of κ |skew ∇φ|²
        g = self.cost * z + self.load
        diag = self.cost.copy()
        for i in range(d):
            gi = g[i * n:(i + 1) * n]
            di = diag[i * n:(i + 1) * n]
            # −κ Σ_p w_p (∇φ_p⁻ᵀ ∇N_a)_i, and the diagonal κ Σ_p w_p (∇φ_p⁻ᵀ ∇N_a)_i² of
            # d²(−log det F) = tr(F⁻¹ dF F⁻¹ dF)
            for q in range(d):
                gi -= kappa * (self.GT[q] @ (w * Finv[:, q, i]))
                if q != i:
                    gi += self.GT[q] @ (w * skew2[:, i, q])
                    di += kappa * np.bincount(idx, w[rows] * grads[:, q] ** 2, minlength=n)
            b = np.einsum("jq,jq->j", Finv[rows, :, i], grads)
            di += kappa * np.bincount(idx, w[rows] * b * b, minlength=n)
            if hV is not None:
                gi += self.NT @ (w * gV[:, i])
                di += np.bincount(idx, (w * hV[:, i, i])[rows] * vals**2, minlength=n)
        return g, diag

    def _hessp(self, Finv: np.ndarray, hV: np.ndarray | None, v: np.ndarray) -> np.ndarray:
        """∇²F v at the point where ∇φ⁻¹ = ``Finv`` and ∇²V = ``hV``."""
        d, n, w, kappa = self.d, self.n, self.w, self.kappa
        Vm = v.reshape(d, n).T
        out = self.cost * v
        dF = np.empty((self.P, d, d))
        for q in range(d):
            dF[:, :, q] = self.G[q] @ Vm
        A = Finv @ dF @ Finv  # the variation of F⁻¹ (up to sign)
        dskew2 = kappa * (dF - dF.transpose(0, 2, 1))
        dy = self.N @ Vm if hV is not None else None
        for i in range(d):
            oi = out[i * n:(i + 1) * n]
            for q in range(d):
                oi += kappa * (self.GT[q] @ (w * A[:, q, i]))
                if q != i:
                    oi += self.GT[q] @ (w * dskew2[:, i, q])
            if hV is not None:
                oi += self.NT @ (w * np.einsum("pj,pj->p", hV[:, i, :], dy))
        return out


def det(F: np.ndarray) -> np.ndarray:
    """det F_p by the formulas of :func:`monge.core.transport.determinant` (the same numbers), in
    numpy: it is called many times per step on small arrays, where threads only cost."""
    d = F.shape[1]
    if d == 1:
        return F[:, 0, 0].copy()
    if d == 2:
        return F[:, 0, 0] * F[:, 1, 1] - F[:, 0, 1] * F[:, 1, 0]
    return (F[:, 0, 0] * (F[:, 1, 1] * F[:, 2, 2] - F[:, 1, 2] * F[:, 2, 1])
            - F[:, 0, 1] * (F[:, 1, 0] * F[:, 2, 2] - F[:, 1, 2] * F[:, 2, 0])
            + F[:, 0, 2] * (F[:, 1, 0] * F[:, 2, 1] - F[:, 1, 1] * F[:, 2, 0]))


def potential_hessian(V, y: np.ndarray, t: float) -> np.ndarray:
    """∇²V(y), (P, dim, dim), by central differences of the gradient, symmetrised."""
    n, d = y.shape
    step = 1e-4 * (max(1.0, float(np.max(np.abs(y)))) if n else 1.0)
    H = np.empty((n, d, d))
    for j in range(d):
        plus = y.copy()
        minus = y.copy()
        plus[:, j] += step
        minus[:, j] -= step
        H[:, :, j] = (V.gradient(plus, t) - V.gradient(minus, t)) / (2 * step)
    return 0.5 * (H + H.transpose(0, 2, 1))
