"""The volume of a gas that fills a closed box, pinned by the nodal geometry (docs/theory.md
§5.2, §5.11; docs/flow.md "Pinned volume").

The point volumes of OTM are updated by V_p ← det(ΔF_p) V_p with the LME gradients at one
quadrature point each. Their sum S(x) = Σ_p J_p(x) V_p is not the volume the body occupies: the
quadrature of the null Lagrangians in det ΔF (the cofactor terms, whose integrals are boundary
terms in the continuum) is not exact, and nodal modes that are isochoric to first order at
every point (local rotations, det(I + W) = 1 + |w|²) raise S at second order. At a uniform
pressure p the Hessian of the discrete energy Σ_p U_p(V_p(x)) holds −p ∇²S, negative along
those modes: a pressurised gas at rest in a closed box is unstable (docs/flow.md "Pinned
volume"; docs/history/flow.md, known problem 1: a 1e-6 perturbation grew to 0.1 in 450
steps in 2D, Σ V_p +1.5 %).

The nodal geometry knows the volume: each material point was born in a simplex e(p) of the
initial mesh, and the simplex's volume V_e(x) = det[x₁ − x₀, …, x_d − x₀]/d! (signed) is an
exact polynomial of its nodes, with Σ_e V_e = the volume inside the boundary nodes for any
motion (a box, while they slide on its walls). Each step the difference between the simplices'
exact volume changes and the points' own, δ_q = ΔV_e(q) − (J_q − 1) V_q, is averaged over the
nodes and given back to the points through the nodal partition φ_pa = N_a(x_p) V_p / V̂_a,
V̂_a = Σ_q N_a(x_q) V_q (Σ_p φ_pa = 1, Σ_a N_a = 1):

    V_p^{n+1} = J_p V_p^n + Σ_a φ_pa Σ_q N_a(x_q) δ_q,

so Σ_p V_p^{n+1} = Σ_p V_p^n + Σ_e ΔV_e: Σ_p V_p is the volume of the box, to round-off, for
every nodal motion. The correction is local (two supports), zero for any affine motion (both
volume changes are exact then) and so Galilean invariant, and it gives the nodal modes that the
LME gradients do not see the stiffness of the simplices. Σ_p V_p − V_box has no second
variation, and at a uniform pressure the Hessian is Σ_p U″_p ∇V_p ∇V_pᵀ ≥ 0: the rest state is
stable. The material sees ΔF_p scaled to this volume change. The forces are the gradient of
this V_p(x):

    f_b = −Σ_q (W_q σ_q − V_q σ̃_q I) ∇N_b(x_q) − Σ_q σ̃_q ∂V_e(q)/∂x_b,

σ̃ the nodal average of the isotropic stress (σ̃_q = Σ_a N_a(x_q) σ̂_a,
σ̂_a = Σ_p N_a(x_p) W_p tr σ_p / (d V̂_a); :func:`monge.core.transport.nodal_average`): the
smooth part of the pressure acts through the exact geometry of the simplices, its fluctuation
through the LME gradients. A uniform pressure p exerts p ∂V_box/∂x_b, the exact ∮ N_b n dS of
the boundary faces, and nothing inside. The forces sum to zero (Σ_b ∇N_b = 0, and V_e is
translation invariant), and their power is exactly the power the material books on the
corrected volume change (the nodal average is self-adjoint): the energy ledger needs no new
term. The wall correction of :func:`monge.solvers.flow.walls.uniform_stress_correction` is not
applied to pinned bodies: this is its consistent form. Under gravity the weight of the pinned
points acts on the same simplices (:func:`simplex_gravity`), so that pressure and weight are
forces of one geometry (a liquid at rest with a free surface and the nodal transfer was
unstable without it; docs/flow.md "Transfers: energy and stability").
"""

from __future__ import annotations

from math import factorial
from typing import NamedTuple

import numba as nb
import numpy as np

from monge.case.flow import FlowCase
from monge.core.geometry import Domain
from monge.core.shape import ShapeFunctions
from monge.core.transport import adjugate3, interpolate, nodal_average, scatter
from monge.errors import CaseError, NumericalError

# The bodies fill the container when their initial volumes sum to its volume to this relative
# tolerance (simplicial meshes of a box do to round-off; a body inside a larger box does not).
FILLS = 1e-9


class Pinned(NamedTuple):
    """The birth simplex (global node ids) of every point of the pinned bodies — all the
    bodies or none — with the sign that makes its initial volume positive."""

    elements: np.ndarray  # (P_pinned, d + 1) int64
    sign: np.ndarray  # (P_pinned,) ±1
    points: np.ndarray  # (P_pinned,) the points' indices


@nb.njit(parallel=True, cache=True)
def _simplex_volumes3(x, elements, sign, gradient, V, G):  # pragma: no cover - compiled
    """:func:`simplex_volumes` in 3D, one pass over the tetrahedra: the operations of its numpy
    form in its order (products rounded, then subtracted, as np.cross does; no fast-math, so
    no FMA), so the same bits without its 20 temporary (ne, 3) arrays (0.075 s of a 0.67 s
    flow step at 1e5 points, one thread)."""
    for e in nb.prange(elements.shape[0]):
        i0 = elements[e, 0]
        i1 = elements[e, 1]
        i2 = elements[e, 2]
        i3 = elements[e, 3]
        a0 = x[i1, 0] - x[i0, 0]
        a1 = x[i1, 1] - x[i0, 1]
        a2 = x[i1, 2] - x[i0, 2]
        b0 = x[i2, 0] - x[i0, 0]
        b1 = x[i2, 1] - x[i0, 1]
        b2 = x[i2, 2] - x[i0, 2]
        c0 = x[i3, 0] - x[i0, 0]
        c1 = x[i3, 1] - x[i0, 1]
        c2 = x[i3, 2] - x[i0, 2]
        # the adjugate's columns: b × c, c × a, a × b
        p0, q0, r0, p1, q1, r1, p2, q2, r2 = adjugate3(a0, a1, a2, b0, b1, b2, c0, c1, c2)
        s = sign[e]
        V[e] = s * ((a0 * p0 + a1 * p1) + a2 * p2) / 6.0
        if not gradient:
            continue
        G[e, 1, 0] = s * p0 / 6.0
        G[e, 1, 1] = s * p1 / 6.0
        G[e, 1, 2] = s * p2 / 6.0
        G[e, 2, 0] = s * q0 / 6.0
        G[e, 2, 1] = s * q1 / 6.0
        G[e, 2, 2] = s * q2 / 6.0
        G[e, 3, 0] = s * r0 / 6.0
        G[e, 3, 1] = s * r1 / 6.0
        G[e, 3, 2] = s * r2 / 6.0
        for k in range(3):
            G[e, 0, k] = -((G[e, 1, k] + G[e, 2, k]) + G[e, 3, k])


def simplex_volumes(x: np.ndarray, elements: np.ndarray, sign: np.ndarray | float = 1.0,
                    gradient: bool = False) -> tuple[np.ndarray, np.ndarray | None]:
    """(signed volumes × ``sign``, and with ``gradient`` their derivatives with respect to the
    vertices, (ne, d + 1, d)): V = det E / d!, E = [x₁ − x₀, …, x_d − x₀], ∂V/∂E = cof E / d!."""
    d = x.shape[1]
    if d == 3:
        ne = elements.shape[0]
        s = np.broadcast_to(np.asarray(sign, dtype=np.float64), (ne,))
        V = np.empty(ne)
        G = np.empty((ne, 4, 3) if gradient else (0, 4, 3))
        _simplex_volumes3(np.ascontiguousarray(x, dtype=np.float64),
                          np.ascontiguousarray(elements, dtype=np.int64),
                          np.ascontiguousarray(s), gradient, V, G)
        return V, (G if gradient else None)
    y = x[elements]
    E = y[:, 1:] - y[:, :1]  # (ne, d, d): row j is the edge x_{j+1} − x₀
    if d == 1:
        cof = np.ones((E.shape[0], 1, 1))
        det = E[:, 0, 0]
    else:
        cof = np.stack([np.stack([E[:, 1, 1], -E[:, 1, 0]], 1),
                        np.stack([-E[:, 0, 1], E[:, 0, 0]], 1)], 1)
        det = E[:, 0, 0] * E[:, 1, 1] - E[:, 0, 1] * E[:, 1, 0]
    s = np.asarray(sign, dtype=float)
    V = s * det / factorial(d)
    if not gradient:
        return V, None
    g = (s[..., None, None] if s.ndim else s) * cof / factorial(d)
    return V, np.concatenate([-g.sum(axis=1, keepdims=True), g], axis=1)


def pinned(case: FlowCase, container: Domain, layout, nodes: np.ndarray,
           volume0: np.ndarray) -> Pinned | None:
    """The pinned points (``discretization.pin_volume``), or None.

    ``"auto"`` (the default): every body, when every face of the container is a wall, no body
    fractures and the bodies fill the container (Σ V⁰_p = its volume to 1e-9); ``"on"``: every
    body (no fracture); ``"off"``: none. Pinning needs one point per simplex, each of the
    simplex's volume (meshes of boxes and balls; the merged slivers of a Delaunay cylinder
    are not)."""
    mode = case.discretization.pin_volume
    if mode == "off":
        return None
    fractures = any(b.fracture is not None for b in case.bodies)
    if mode == "on" and fractures:
        raise CaseError("discretization.pin_volume",
                        "\"on\" does not go with fracture (debris leaves the volume)")
    if mode == "auto":
        closed = bool(case.walls) and case.wall_faces is None
        vol = container.volume
        if fractures or not closed or abs(float(np.sum(volume0)) - vol) > FILLS * vol:
            return None
    els, idx = [], []
    for b, (ns, ps, el) in enumerate(zip(layout.node_slices, layout.point_slices,
                                         layout.elements, strict=True)):
        el = None if el is None else np.asarray(el, dtype=np.int64)
        ok = el is not None and el.shape[0] == ps.stop - ps.start
        if ok:
            V, _ = simplex_volumes(nodes, el + ns.start)
            ok = bool(np.allclose(np.abs(V), volume0[ps], rtol=FILLS, atol=0.0))
        if not ok:
            if mode == "on":
                raise CaseError("discretization.pin_volume",
                                f"body {b}: its points are not one per simplex of its mesh")
            return None
        els.append(el + ns.start)
        idx.append(np.arange(ps.start, ps.stop))
    elements = np.concatenate(els)
    return Pinned(elements, np.sign(simplex_volumes(nodes, elements)[0]), np.concatenate(idx))


class PinTerms(NamedTuple):
    """What the forces of a step leave for its volume update: the simplices' volumes at the
    start of the step."""

    simplex_volume: np.ndarray


def pinned_forces(pins: Pinned | None, sf: ShapeFunctions, nodes: np.ndarray, Vs: np.ndarray,
                  volume: np.ndarray) -> tuple[np.ndarray, np.ndarray | None, PinTerms | None]:
    """(the stress–volume products with V_q σ̃_q I taken out, the force of σ̃ through the
    simplices −Σ_q σ̃_q ∂V_e(q)/∂x_b, what the volume update needs) of the pinned points
    (module docstring); (``Vs``, None, None) when nothing is pinned."""
    if pins is None:
        return Vs, None, None
    d = Vs.shape[1]
    i = pins.points
    k = np.arange(d)
    out = Vs.copy()
    if i.shape[0] == volume.shape[0]:  # all the points (i = 0, 1, …): no gathers
        iso = np.trace(Vs, axis1=1, axis2=2) / (d * np.where(volume > 0, volume, 1.0))
        smooth = nodal_average(sf, volume, iso)  # σ̃_q
        out[:, k, k] -= (smooth * volume)[:, None]
    else:
        w = np.zeros(volume.shape[0])
        w[i] = volume[i]
        iso = np.trace(Vs, axis1=1, axis2=2) / (d * np.where(w > 0, w, 1.0))
        smooth = nodal_average(sf, w, iso)[i]
        out[i[:, None], k, k] -= (smooth * volume[i])[:, None]
    Ve, G = simplex_volumes(nodes, pins.elements, pins.sign, gradient=True)
    # bincount adds in the order of the elements, as np.add.at does, at a fraction of its cost
    el = pins.elements.ravel()
    fe = (-smooth[:, None, None] * G).reshape(-1, d)
    f = np.stack([np.bincount(el, weights=fe[:, c], minlength=nodes.shape[0])
                  for c in range(d)], axis=1)
    return out, f, PinTerms(Ve)


def pin(pins: Pinned | None, terms: PinTerms | None, sf: ShapeFunctions, x_new: np.ndarray,
        J: np.ndarray, dF: np.ndarray, volume: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(J, ΔF) of the pinned points with the volume change of the module docstring (``volume``
    the points' volumes at the start of the step), so that Σ_p J_p V_p changes by exactly the
    change of the simplices' volumes; unchanged when ``pins`` is None."""
    if pins is None:
        return J, dF
    i = pins.points
    everyone = i.shape[0] == J.shape[0]  # all the points (i = 0, 1, …): no gathers
    dVe = simplex_volumes(x_new, pins.elements, pins.sign)[0] - terms.simplex_volume
    both = np.zeros((J.shape[0], 2))
    if everyone:
        both[:, 0] = dVe - (J - 1.0) * volume
        both[:, 1] = volume
    else:
        both[i, 0] = dVe - (J[i] - 1.0) * volume[i]
        both[i, 1] = volume[i]
    both = scatter(sf, both)
    Va = both[:, 1]
    share = interpolate(sf, np.divide(both[:, 0], Va, out=np.zeros_like(Va), where=Va > 0))
    if everyone:
        J_new = J + share
    else:
        J_new = J.copy()
        J_new[i] = J[i] + share[i]
    if not np.all(J_new[i] > 0):
        p = int(i[np.flatnonzero(~(J_new[i] > 0))[0]])
        raise NumericalError(f"inverted volume at material point {p} (pinned volume), "
                             f"J = {J_new[p]:.3g}; reduce [time] cfl (time.dt where it is fixed)")
    d = dF.shape[1]
    ratio = J_new / J
    return J_new, dF * (ratio if d == 1 else ratio ** (1.0 / d))[:, None, None]


def simplex_gravity(pins: Pinned, mass: np.ndarray, g: np.ndarray, n_nodes: int) -> np.ndarray:
    """The weight of the pinned points on the simplices that carry their volume: each point's
    m_p g shared equally by the d + 1 vertices of its birth simplex, f_b = Σ_{p: b ∈ e(p)}
    m_p g/(d + 1), the gradient of W_g = −Σ_p m_p g·c_e(p) with c_e the simplex's centroid
    (docs/flow.md "Pinned volume").

    The pinned pressure acts through the exact volumes of these simplices; a weight that acts
    through the LME geometry instead (m_a g with m_a = Σ_p N_a(x_p) m_p, the points at
    x_p = Σ_a N_a x_a) lets nodal motions that keep the simplices' volumes lower the points'
    potential energy with nothing to resist them: a liquid at rest under gravity with a free
    surface and the nodal transfer was unstable that way (K grew ×20 in 0.9 s at h = H/5 and
    H/10 alike, docs/flow.md "Transfers: energy and stability"). With both on the simplices
    that instability is gone (a slower one remains at h = H/10 after two periods, same page).
    The weights sum to M g, so momentum stays exact; a boundary node's weight is its share of
    the simplices, not its lumped mass (an O(h) boundary layer in a free fall)."""
    d = pins.elements.shape[1] - 1
    share = mass[pins.points] / (d + 1)
    w = np.bincount(pins.elements.ravel(), weights=np.repeat(share, d + 1), minlength=n_nodes)
    return w[:, None] * np.asarray(g, dtype=float)[None, :]
