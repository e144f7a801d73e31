"""Glide: the plane each monopole moves in, and the directions its node may move along.

docs/theory.md §6.7 and §6.11.  A monopole of non-screw character glides on the plane normal to
b x xi; a screw monopole (|b x xi| < sin(screw_angle) |b| |xi|) keeps its plane, or, when slip
systems are given (``[crystal] slip_systems``, e.g. the 12 BCC {110}<111> systems), takes the
slip plane containing b with the largest resolved shear |n . sigma . b| (applied plus internal
stress at the monopole): cross-slip.  A node moves normal to its line within its glide plane
(one direction, n x t): motion along the line is a reparametrisation in the continuum, and
leaving it out keeps monopoles from sliding past pins or into clusters.  Pinned monopoles
neither move nor turn.
"""

from __future__ import annotations

import math

import numpy as np

from monge.solvers.dislocations.elasticity import stress_at
from monge.solvers.dislocations.model import Model

__all__ = ["PLANE_HOLD", "glide_basis", "glide_normals"]

# A non-screw monopole keeps the glide plane it is on where b x xi lies within this angle
# (radians) of it.  Near screw character the plane b x xi / |b x xi| amplifies a tilt of xi out
# of the plane by 1/sin(angle to b); the node then moves along the tilted plane, which tilts
# xi further: measured on a Frank-Read source's emitted loop (L = 20 a, 1.4 tau_HL), a round-off
# tilt grew to 7e-6 a out of the glide plane by t = 5 400 and to 0.5 a by t = 5 940, where the
# screw front left its plane and the step could not be cut small enough.  A real change of
# plane (cross-slip, a line that is not planar) is far above this.
PLANE_HOLD = 1e-6


def glide_normals(model: Model, x, b, xi, normals,
                  interacting: np.ndarray | None = None) -> tuple[np.ndarray, int]:
    """Glide-plane normals: b x xi for non-screw monopoles; a screw monopole keeps its plane
    or takes the slip plane of largest resolved shear among the systems containing b (the
    stress of the ``interacting`` monopoles, a mask, None: all).  Also the number of screw
    monopoles that changed plane (cross-slips)."""
    cr = model.case.crystal
    bh = b / np.linalg.norm(b, axis=1)[:, None]
    t = xi / np.linalg.norm(xi, axis=1)[:, None]
    c = np.cross(bh, t)
    s = np.linalg.norm(c, axis=1)
    screw = s < math.sin(math.radians(cr.screw_angle))
    out = normals.copy()
    new, old = c[~screw] / s[~screw, None], normals[~screw]
    hold = np.abs(np.einsum("ai,ai->a", new, old)) >= math.cos(PLANE_HOLD)
    out[~screw] = np.where(hold[:, None], old, new)
    switched = 0
    if cr.systems and np.any(screw):
        switched = _cross_slip(model, x, b, xi, bh, np.flatnonzero(screw), out,
                               interacting)
    return out, switched


def _cross_slip(model: Model, x, b, xi, bh, idx, out, interacting=None) -> int:
    """Move each screw monopole ``idx`` to the slip plane containing b of largest resolved
    shear, if it beats the current plane by 0.1% (``out`` in place); the number moved."""
    cr = model.case.crystal
    p = model.params
    src = slice(None) if interacting is None else interacting
    sig = stress_at(x[idx], x[src], b[src], xi[src], p.mu, p.nu, p.a,
                    kernel=model.kernel) + model.sigma
    sn = np.array([q[0] for q in cr.systems])
    sd = np.array([q[1] for q in cr.systems])
    switched = 0
    for j, a in enumerate(idx):
        ok = np.linalg.norm(np.cross(sd, bh[a]), axis=1) < 1e-6
        if not np.any(ok):
            continue
        cand = sn[ok]
        tau = np.abs(np.einsum("ki,ij,j->k", cand, sig[j], bh[a]))
        cur = abs(out[a] @ sig[j] @ bh[a])
        k = int(np.argmax(tau))
        if tau[k] > (1 + 1e-3) * cur and abs(abs(cand[k] @ out[a]) - 1) > 1e-9:
            out[a] = cand[k]
            switched += 1
    return switched


def glide_basis(model: Model, xi, normals, pinned) -> np.ndarray:
    """(n, 3, k) orthonormal bases of the allowed nodal displacements.

    A dislocation moves normal to itself: with the glide constraint the one direction
    n x t (in the glide plane, normal to the line; k = 1), without it the plane normal to the
    line (k = 2).  Motion along the line is a reparametrisation in the continuum; leaving it
    out keeps monopoles from sliding along their line (past a pinning point, or into clusters).
    """
    m = xi.shape[0]
    t = xi / np.linalg.norm(xi, axis=1)[:, None]
    if not model.case.crystal.glide:
        e = np.eye(3)[np.argmin(np.abs(t), axis=1)]
        e1 = np.cross(t, e)
        e1 /= np.linalg.norm(e1, axis=1)[:, None]
        basis = np.stack([e1, np.cross(t, e1)], axis=2)
    else:
        n = normals / np.linalg.norm(normals, axis=1)[:, None]
        e = np.cross(n, t)
        en = np.linalg.norm(e, axis=1)
        bad = en < 1e-12  # line element along the glide normal: no glide direction
        e[bad] = 0.0
        en[bad] = 1.0
        basis = (e / en[:, None])[:, :, None]
    basis = basis.copy() if m else np.zeros((0, 3, 1))
    basis[pinned] = 0.0
    return basis
