"""The monopoles of the initial lines: the ``[[loops]]`` entries of a case.

docs/theory.md §6.2: each loop is a closed line of one Burgers vector, cut into monopoles at
the midpoints of equal pieces (:mod:`monge.core.lines.curves`).  A glide loop has b in its
plane and glides on it; a prismatic loop has b along its normal and glides on the cylinder
n = b x xi; a Frank-Read source is a closed rectangle whose source side glides between two
pins while its other three sides are pinned; a rectangle is a free glide loop whose long sides
are two straight dislocations of opposite sign (with ``pinned_ends``, two segments of opposite
sign pinned at their ends: a dipole).
"""

from __future__ import annotations

import math

import numpy as np

from monge.case.dislocations import DislocationCase, LoopSpec
from monge.core.lines import circular_loop, unit

__all__ = ["ARMS", "ARM_LEAN", "ARM_TILT", "PIN_ELEMENTS", "initial_monopoles", "loop_monopoles"]

# The pinned arms that close a Frank-Read source, per transport scheme (docs/dislocations.md
# "Pinned lines", "the pinned corner"): "normal" (the default), two arms along the plane
# normal.  Near its end an arm of b in the glide plane has a resolved shear on the plane odd
# about the pin in both in-plane directions (~ sin 2 phi, 0.019 mu b / a at 1.5 a, 0.011 at
# 4 a): it holds back the line leaving the pin into the source's side and drives it once it
# has turned past the glide direction, where the first 3 a of line then carry no back-stress
# (3x the driving force of the arc's middle at h = 0.8 L).  For measurements, both worse on
# the source of L = 40 a at 1.4 tau_HL: "lean", arms leaning over the source by ARM_LEAN from
# the normal (balanced past the semicircle, but they hold the line back before it; torn at
# h = 0.18 L), and "split", two arms of b/2 at each pin tilted by +-ARM_TILT towards and
# against the glide direction, whose near fields cancel to a third (the line's own deficit of
# back-stress next to an end is then left uncompensated from the start; torn at h = 0.12 L)
ARMS: dict | str = {"line-based": "normal", "line-free": "normal"}
ARM_LEAN = 45.0  # degrees from the normal, "lean" arms
ARM_TILT = 52.5  # degrees from the normal, "split" arms
PIN_ELEMENTS = True  # False: no short pinned monopoles at the pins, the free line ends on the
# arms (measured: the same source tears at h = 0.30 L instead of 0.85 L), for measurements


def _polygon(vertices: np.ndarray, spacing: float, counts: dict | None = None):
    """Monopoles at the midpoints of equal pieces of each side of a closed polygon (``counts``
    fixes the number on some sides)."""
    xs, xis, side = [], [], []
    for k in range(len(vertices)):
        p, q = vertices[k], vertices[(k + 1) % len(vertices)]
        n = max(1, int(round(np.linalg.norm(q - p) / spacing)))
        if counts and k in counts:
            n = counts[k]
        s = (np.arange(n) + 0.5) / n
        xs.append(p + s[:, None] * (q - p))
        xis.append(np.tile((q - p) / n, (n, 1)))
        side.append(np.full(n, k))
    return np.vstack(xs), np.vstack(xis), np.concatenate(side)


def _arms(nrm: np.ndarray, d: np.ndarray, scheme: str):
    """[(direction at A, direction at B, share of b)] of the pinned arms that close a
    Frank-Read source A -> B (d from A to B)."""
    arms = ARMS.get(scheme, "normal") if isinstance(ARMS, dict) else ARMS
    if arms == "normal":
        return [(nrm, nrm, 1.0)]
    if arms == "lean":
        c, s = math.cos(math.radians(ARM_LEAN)), math.sin(math.radians(ARM_LEAN))
        return [(c * nrm + s * d, c * nrm - s * d, 1.0)]
    if arms != "split":
        raise ValueError(f"unknown Frank-Read arms {arms!r}")
    # two arms of b/2 each, tilted by +-ARM_TILT from the normal towards the glide direction:
    # a pinned line of its own Burgers vector, closed with its return sides
    e = np.cross(nrm, d)
    c, s = math.cos(math.radians(ARM_TILT)), math.sin(math.radians(ARM_TILT))
    return [(c * nrm + s * e, c * nrm + s * e, 0.5), (c * nrm - s * e, c * nrm - s * e, 0.5)]


def loop_monopoles(spec: LoopSpec, scheme: str = "line-free"):
    """(x, b, xi, normals, pinned, inert) of one [[loops]] entry (``scheme``: the transport
    scheme, which picks the arms of a Frank-Read source, :data:`ARMS`; ``inert``: the closing
    sides of a source with ``arms = "inert"``, which take no part in the elastic energy)."""
    nrm = unit(spec.normal)
    if spec.kind == "frank-read":
        d = unit(spec.direction)
        c = np.asarray(spec.center, float)
        L, H = spec.length, spec.arm_length
        A, B = c - 0.5 * L * d, c + 0.5 * L * d
        # the source: free monopoles between two short pinned ones at its ends (the pins, 1/10
        # of the spacing long: a pinned monopole keeps its line element, and a long one would
        # stand across the line once it has turned about the pin by more than 90 degrees).
        # The free run gets 12 k - 1 monopoles (at least the number asked for less two), so
        # that it spans a multiple of 12 steps between the pins and the transport nodes can
        # be spread evenly along it (monge.core.lines.regular_nodes)
        n_free = 12 * math.ceil((spec.monopoles - 1) / 12) - 1
        spacing = L / (n_free + 0.2)
        eps = 0.1 * spacing
        s_free = eps + spacing * (np.arange(n_free) + 0.5)
        xs = np.concatenate([[0.5 * eps], s_free, [L - 0.5 * eps]])
        xis = np.concatenate([[eps], np.full(n_free, spacing), [eps]])
        if not PIN_ELEMENTS:  # the free line ends on the arms
            spacing = L / n_free
            xs = spacing * (np.arange(n_free) + 0.5)
            xis = np.full(n_free, spacing)
        burgers = np.asarray(spec.burgers, float)
        x, xi = [A + xs[:, None] * d], [xis[:, None] * d]
        b = [np.tile(burgers, (xs.size, 1))]
        for up_a, up_b, share in _arms(nrm, d, scheme):
            # arms that lean over the source end where the return side is still 0.3 L long
            lean = max(float(np.dot(up_a, d)), 0.0)
            arm = min(H, 0.35 * L / lean) if lean > 0 else H
            xa, xia, side = _polygon(np.array([A, B, B + arm * up_b, A + arm * up_a]), spacing)
            keep = side != 0
            x.append(xa[keep])
            xi.append(xia[keep])
            b.append(np.tile(share * burgers, (int(keep.sum()), 1)))
        x, xi, b = np.vstack(x), np.vstack(xi), np.vstack(b)
        inert = np.zeros(x.shape[0], bool)
        pinned = np.ones(x.shape[0], bool)  # the arms, the return sides and the pins stay put
        pinned[int(PIN_ELEMENTS):n_free + int(PIN_ELEMENTS)] = False
        if spec.arms == "inert":  # the closing sides, not the source with its pins
            inert[n_free + 2 * int(PIN_ELEMENTS):] = True
    elif spec.kind == "rectangle":
        d = unit(spec.direction)
        e = np.cross(nrm, d)  # d x e = n: the sides run counter-clockwise about n
        c = np.asarray(spec.center, float)
        hl, hw = 0.5 * spec.length, 0.5 * spec.arm_length
        corners = np.array([c - hl * d - hw * e, c + hl * d - hw * e, c + hl * d + hw * e,
                            c - hl * d + hw * e])
        x, xi, side = _polygon(corners, 2 * (spec.length + spec.arm_length) / spec.monopoles)
        b = np.tile(np.asarray(spec.burgers, float), (x.shape[0], 1))
        pinned = np.zeros(x.shape[0], bool)
        if spec.pinned_ends:
            # a dipole: the short sides (1 and 3) and the last width/2 of each long side stay
            # put.  With the short sides alone pinned, the 90-degree corners round off (the loop's
            # line tension pulls both lines inward there), the lines met 4-12 a from the
            # corners, in a stretch of mixed character, and the cusps there took 1/64 substeps;
            # with pinned stubs along the lines the free segments start straight from their
            # pins and meet first in the middle, where the force is that of two straight lines
            pinned = (side % 2 == 1) | (np.abs((x - c) @ d) > hl - hw)
    else:
        x, b, xi = circular_loop(spec.center, nrm, spec.radius, spec.burgers, spec.monopoles)
        pinned = np.full(x.shape[0], bool(spec.pinned))
    normals = np.tile(nrm, (x.shape[0], 1))
    if spec.kind == "prismatic":  # glide cylinder: n = b x xi
        normals = np.cross(b, xi)
        normals /= np.linalg.norm(normals, axis=1)[:, None]
    if spec.kind != "frank-read":
        inert = np.zeros(x.shape[0], bool)
    return x, b, xi, normals, pinned, inert


# ---------------------------------------------------------------------------------------------


def initial_monopoles(case: DislocationCase):
    """(x, b, xi, normals, pinned, line, inert) of all the loops of ``case``, ``line`` the
    index of the loop each monopole belongs to."""
    parts = [loop_monopoles(s, case.transport.scheme) for s in case.loops]
    x, b, xi, normals, pinned, inert = (np.vstack([p[k] for p in parts]) if k < 4 else
                                        np.concatenate([p[k] for p in parts])
                                        for k in range(6))
    line = np.concatenate([np.full(p[0].shape[0], i) for i, p in enumerate(parts)])
    return x, b, xi, normals, pinned, line, inert
