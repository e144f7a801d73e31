r"""One incremental step: the minimiser of the incremental energy-dissipation functional.

docs/theory.md §6.3, §6.7, §6.8; the incremental minimum principle of Mielke & Ortiz (ESAIM:
COCV 14 (2008) 494) as Deffo, Ariza & Ortiz (JMPS 122 (2019) 566) use it for dislocations::

    u = argmin  D(u) + E(alpha') - E(alpha) - [W(alpha') - W(alpha)],
    alpha' = phi# alpha:  x_a' = x_a + (N u)_a,  xi_a' = xi_a + (W_op u)_a,  b_a' = b_a,

over the displacements u_c of the nodes of the transport map (:mod:`monge.core.lines`), with E
the non-singular elastic energy plus the core energy, W the work of the applied stress
(:mod:`monge.solvers.dislocations.energies`) and the drag D = sum_c B L_c |u_c|^2 / (2 dt)
(L_c = sum_a N_ac |xi_a|, the line length a node carries).  The energy depends on u through the
positions *and* the line elements; the gradient handed to scipy.optimize is exact:

    dF/du_c = B L_c u_c / dt + sum_a N_ac dE/dx_a + sum_a W_ac dE/dxi_a  (- the same for W),

with W_ac = xi_a . grad N_c(x_a) (the chain through the transport).  At the minimum,
B L_c v_c = f_c (the Peach-Koehler force gathered on the node, resolved on its glide
direction): linear mobility M = 1/B per unit length.  A minimiser that does not converge is a
NumericalError (exit code 3) that says why.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.optimize as so

from monge.core.lines import LineStencil
from monge.errors import NumericalError
from monge.solvers.dislocations.energies import (
    applied_work,
    applied_work_and_gradients,
    core_energy,
    elastic_energy,
    elastic_energy_and_gradients,
)
from monge.solvers.dislocations.glide import glide_basis
from monge.solvers.dislocations.model import Model, State

__all__ = ["CONSISTENT_EPS", "DRAG", "StepInfo", "incremental_energy", "minimise_step",
           "nodal_drag"]

RESTARTS = 4  # restarts clear the L-BFGS memory after a precision-limited stop
DRAG = "lumped"  # "consistent": the monopoles' own drag sum_a B |xi_a| |(N u)_a|^2 / (2 dt)
# plus CONSISTENT_EPS of the lumped one (which damps the nodal patterns N nearly annihilates),
# so that line modes shorter than the map's support relax at their physical rate instead of
# |N(k)|^2 of it (measured: the 0.4 a source tears two steps later, at its pins;
# docs/dislocations.md "Pinned lines", "the monopoles' own drag"); for measurements
CONSISTENT_EPS = 0.1


@dataclass(frozen=True)
class StepInfo:
    """What the minimiser did: its iterations, |grad F| at the end relative to the start, and
    the largest displacement of a monopole."""

    iterations: int
    gradient_ratio: float
    max_displacement: float


def nodal_drag(model: Model, stencil: LineStencil, xi: np.ndarray, dt: float) -> np.ndarray:
    """B L_c / dt for every node c: the drag D = sum_c B L_c |u_c|^2 / (2 dt) lumped on the
    nodes (docs/theory.md §6.7, ours).

    L_c = sum_a N_ac |xi_a| is the line length node c carries (exact for uniform motion;
    floored where negative weights dominate).  The monopoles' own D = sum_a B |xi_a|
    |(N u)_a|^2 / (2 dt) would leave the nodal patterns that N nearly annihilates undamped.
    """
    L = np.asarray(stencil.N.T @ np.linalg.norm(xi, axis=1)).ravel()
    L = np.maximum(L, 0.25 * float(np.mean(L)) if L.size else 1.0)
    return model.case.material.drag * L / dt


def incremental_energy(model: Model, st: State):
    """The energy part of the incremental functional (docs/theory.md §6.3, eq. 6.3) as a
    function of the nodal displacements, ``u -> (dE - dW, dF/du)``, and (E0, W0) at u = 0.

    The configuration is pushed forward by the stencil (x + N u, xi + W u: §6.4) and the
    gradient chained back through it, N^T (dE/dx - dW/dx) + W^T (dE/dxi - dW/dxi) (§6.5).
    """
    sig = model.sigma
    x, b, xi = st.x, st.b, st.xi
    W, N = st.stencil.W, st.stencil.N
    WT, NT = W.T.tocsr(), N.T.tocsr()
    mask = st.interacting
    e0 = elastic_energy(model, x, b, xi, mask) + core_energy(model, b, xi)[0]
    w0 = applied_work(x, b, xi, sig)

    def force_terms(u):
        xn = x + N @ u  # phi(x_a)
        xin = xi + W @ u  # grad phi(x_a) xi_a
        e, gx, gxi = elastic_energy_and_gradients(model, xn, b, xin, mask)
        ec, gc = core_energy(model, b, xin)
        w, wx, wxi = applied_work_and_gradients(xn, b, xin, sig)
        g = NT @ (gx - wx) + WT @ (gxi + gc - wxi)
        return (e + ec - e0) - (w - w0), g

    return force_terms, e0, w0


def _scaled_functional(force_terms, P, sq, scale, k, consistent=None):
    """F in the scaled glide coordinates v: u_c = P_c y_c, z_c = sqrt(B L_c / dt) y_c and
    z = scale v (so that |grad F(0)| = 1 and D = |z|^2 / 2).  Returns (fun, unpack): F and its
    gradient at v (both over scale^2), and the nodal displacements u of v.  ``consistent``
    = (N, B |xi| / dt, eps): D = eps |z|^2 / 2 + sum_a B |xi_a| |(N u)_a|^2 / (2 dt)."""

    def unpack(v):
        z = v.reshape(-1, k) * scale
        return np.einsum("aik,ak->ai", P, z / sq)

    def fun(v):
        u = unpack(v)
        de_w, g = force_terms(u)
        z = v.reshape(-1, k) * scale
        if consistent is None:
            f = 0.5 * float(np.sum(z * z)) + de_w
            gz = z + np.einsum("aik,ai->ak", P, g) / sq
        else:
            N, bl, eps = consistent
            mu = N @ u
            f = 0.5 * eps * float(np.sum(z * z)) + 0.5 * float(np.sum(bl[:, None] * mu * mu)) \
                + de_w
            g = g + N.T @ (bl[:, None] * mu)
            gz = eps * z + np.einsum("aik,ai->ak", P, g) / sq
        return f / scale**2, (gz / scale).ravel()

    return fun, unpack


def _minimise(fun, v0, s, gtol):
    """L-BFGS-B (or trust-constr) from ``v0``, restarted while |grad F| is above solver.rtol:
    (v, iterations, the last scipy result, |grad F(v)| relative to |grad F(0)| = 1)."""
    v, nit, res = v0, 0, None
    for _ in range(RESTARTS):
        if s.method == "L-BFGS-B":
            res = so.minimize(fun, v, jac=True, method="L-BFGS-B",
                              options={"maxiter": s.max_iter, "maxcor": 30, "ftol": 0.0,
                                       "gtol": gtol})
        else:
            res = so.minimize(fun, v, jac=True, method="trust-constr", hess=so.BFGS(),
                              options={"maxiter": s.max_iter, "gtol": gtol, "xtol": 1e-14})
        v = res.x
        nit += int(res.get("nit", 0))
        ratio = float(np.linalg.norm(fun(v)[1]))  # relative to |grad F(0)| = 1 here
        if ratio <= s.rtol or not np.isfinite(res.fun):
            break
    return v, nit, res, ratio


def minimise_step(model: Model, st: State, normals: np.ndarray, dt: float):
    """The nodal displacements u (n, 3) of one incremental step, and what the minimiser did.

    Monopoles move to phi(x_a) = x_a + (N u)_a and their line elements to xi_a + (W u)_a
    (docs/theory.md §6.4).  The unknowns are glide coordinates y of the nodes (u_c = P_c y_c,
    :func:`~monge.solvers.dislocations.glide.glide_basis`), scaled by the dissipation
    (z_c = sqrt(B L_c / dt) y_c, :func:`nodal_drag`) and by the initial driving force; the
    first guess is the explicit (forward Euler) step (docs/theory.md §6.8).
    """
    nodes = st.stencil.nodes
    if np.all(st.pinned[nodes]):  # nothing can move (the free lines have left: a sink)
        return np.zeros((nodes.shape[0], 3)), StepInfo(0, 0.0, 0.0)
    drag = nodal_drag(model, st.stencil, st.xi, dt)
    P = glide_basis(model, st.xi[nodes], normals[nodes], st.pinned[nodes])
    k = P.shape[2]
    sq = np.sqrt(drag)[:, None]
    force_terms, e0, w0 = incremental_energy(model, st)
    n = nodes.shape[0]
    _, g0 = force_terms(np.zeros((n, 3)))
    gz0 = np.einsum("aik,ai->ak", P, g0) / sq  # gradient in z at z = 0
    scale = float(np.linalg.norm(gz0))
    if not scale > 0:
        return np.zeros((n, 3)), StepInfo(0, 0.0, 0.0)
    consistent = None
    if DRAG == "consistent":
        bl = model.case.material.drag * np.linalg.norm(st.xi, axis=1) / dt
        consistent = (st.stencil.N, np.where(st.pinned, 0.0, bl), CONSISTENT_EPS)
    fun, unpack = _scaled_functional(force_terms, P, sq, scale, k, consistent)
    v0 = -(gz0 / scale).ravel()  # the explicit (forward Euler) step
    s = model.case.solver
    gtol = s.rtol / math.sqrt(v0.size)
    # F is a difference of energies of size |E0|: it is known to ~1e-15 |E0| only, which
    # bounds the gradient reduction any line search can certify (~ sqrt of that, scaled)
    noise = 1e-15 * (abs(e0) + abs(w0) + 1e-300) / scale**2
    floor = max(s.rtol, 30.0 * math.sqrt(noise))
    v, nit, res, ratio = _minimise(fun, v0, s, gtol)
    if not np.isfinite(res.fun) or ratio > max(10 * s.rtol, floor):
        raise NumericalError(
            f"the incremental minimisation ({s.method}) failed at t = {st.t:.6g}: "
            f"{res.message} after {nit} iterations, |grad F| reduced only to "
            f"{ratio:.2e} of its initial value (solver.rtol = {s.rtol:g}, precision floor "
            f"{floor:.1e}); reduce time.dt or raise solver.max_iter")
    u = unpack(v)
    moved = st.stencil.N @ u
    return u, StepInfo(nit, ratio,
                       float(np.sqrt(np.max(np.sum(moved * moved, axis=1)))))
