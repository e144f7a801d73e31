"""The transport map of a configuration: its nodes and its line stencil, with the case's
``[transport]`` parameters (docs/theory.md §6.4, §6.9; the geometry is :mod:`monge.core.lines`).

Line-based scheme (``transport.scheme = "line-based"``): each line's stencils take nodes of that
line only (State.line), so that loops of one Burgers vector near each other are transported
independently and closed on their own, and the nodes are every d-th monopole along each
recovered line.

Line-free scheme (``"line-free"``, the seeds'; Deffo, Ariza & Ortiz, JMPS 122 (2019) 566): the
nodes are the monopoles themselves and the stencil of a monopole takes every node of its
Burgers vector and about its sense within the support (docs/theory.md §6.4): no line label and
no line order enter, only the measure (x_a, b_a, xi_a).  Lines of opposite sign (one Burgers
vector, opposite line elements) never share a stencil, so that they can approach, meet and
annihilate (:mod:`monge.solvers.dislocations.measure`).
"""

from __future__ import annotations

import numpy as np

from monge.core.lines import LineStencil, line_stencil, multiplicity_classes, regular_nodes
from monge.core.lines.closure import junction_groups
from monge.solvers.dislocations.model import Model

__all__ = ["MIN_NODES", "transport_nodes", "transport_stencil"]

MIN_NODES = 12  # transport nodes per loop at least
PIN_TURN = False  # line-free: point pins (pinned, shorter than min_spacing) turn with the line
# (measured: the source of L = 40 a at 1.4 tau_HL then tears at h = 0.45 L instead of 0.81 L;
# docs/dislocations.md "Pinned lines"), off
PIN_MAP = "dirichlet"  # line-free: the map held at zero at the pins; "blend": the former rule;
# "mirror": at point pins the map interpolates through mirror nodes of the free line reflected
# through the pin (core.lines _mirror_map; measured: the source of L = 40 a at 1.4 tau_HL tears
# earlier, at h = 0.63 L instead of 0.81 L; docs/dislocations.md "Pinned lines"), for measurements
PIN_RADIUS: float | None = None  # line-free: the radius of the map held at zero at the pins
# (None: transport.support), for measurements of the support apart from it (support 3.5 a
# with the pin radius kept at 2.5 a tore the 0.4 a source at h = 1.38 L, with it 2.04 L)
PIN_NODAL: tuple | None = None  # line-free, with PIN_MAP = "dirichlet": (r_in, r_out, h_loc),
# radii in core radii, h_loc in median monopole lengths: next to a point pin the monopoles
# move by their own nodal displacement (as the node next to a pinned node in nodal DDD),
# blended into the map beyond
# (core.lines _nodal_rows; measured: the source of L = 40 a at 1.4 tau_HL tears at step 1-2;
# docs/dislocations.md "Pinned lines", "nodal rows at the pins"), off


def transport_stencil(model: Model, x, b, xi, node, pinned, line=None) -> LineStencil:
    """The line stencil of the configuration on the nodes ``node`` (a mask), pinned monopoles
    fixed."""
    tr = model.case.transport
    h, blend = None, False
    group = None
    if tr.scheme == "line-free":
        # every monopole is a node: the support is set by transport.support (a length of the
        # map, a few core radii), not by the monopole spacing.  With h = h_factor x spacing
        # (1.3 a) kinks grew on a pinned source within 10 steps, starting where the rows stop
        # reaching the pinned nodes (core.lines keeps the plain values in rows that reach a
        # pinned node, the corrected ones elsewhere); measured on a slightly bowing source
        # (L = 30 a, 24 steps): kinks at h = 1.3 a, 2 a, 3 a and 4 a, smooth at 2.5 a.  A
        # source bowing far (L = 40 a, 1.4 tau_HL) still develops them there
        # (docs/dislocations.md "Line-free scheme"); the switch became a blend (core.lines
        # _one_map), which kept the kink at the switch radius from growing at dt = 5 but not
        # the one 1-3 a from the pins.  Now the map is held at zero at the pins by a weight
        # function of radius transport.support (core.lines _dirichlet_map, with the
        # Gaussian): the source of L = 40 a at 1.4 tau_HL runs to h = 0.8 L instead of
        # tearing at 0.3 L (docs/dislocations.md "Pinned lines")
        line = None
        h, blend = tr.support, True
        if tr.junctions:
            # after a junction the lines of a Burgers vector end on it: its columns are
            # closed with those of the lines it joins, on sum_a b_a W_ac (core.lines.closure)
            groups = junction_groups(b)
            if groups.size and groups.max() + 1 < multiplicity_classes(b)[1].shape[0]:
                group = groups
    dirichlet = blend and PIN_MAP in ("dirichlet", "mirror") and tr.shape == "gaussian"
    # point pins: pinned monopoles shorter than min_spacing (the two pins of a source; the
    # arms and the return side are pinned monopoles of the line's spacing)
    point = np.asarray(pinned, bool) & (np.linalg.norm(xi, axis=1) < tr.min_spacing)
    turning = point if dirichlet and PIN_TURN else None
    mirror = point if dirichlet and PIN_MAP == "mirror" and np.any(point) else None
    nodal = None
    if dirichlet and PIN_NODAL is not None and mirror is None and np.any(point):
        nodal = (point, *PIN_NODAL)
    return line_stencil(x, b, xi, nodes=np.flatnonzero(node), fixed=pinned, shape=tr.shape, h=h,
                        gamma=tr.gamma, tol=tr.tol, h_factor=tr.h_factor, closure=tr.closure,
                        order=tr.order, line=line, pin_blend=blend,
                        pin_radius=(PIN_RADIUS or tr.support) if dirichlet else None,
                        turning=turning, mirror=mirror, groups=group, nodal=nodal,
                        metric=tr.closure_metric)


def transport_nodes(model: Model, x, xi, line, b, pinned, previous=None) -> np.ndarray:
    """Transport nodes about transport.node_spacing apart, at least MIN_NODES per loop, evenly
    along each line (every d-th monopole); pinned monopoles are (immobile) nodes: anchors."""
    if x.shape[0] == 0:
        return np.zeros(0, bool)
    if model.case.transport.scheme == "line-free":
        return np.ones(x.shape[0], bool)  # the monopoles themselves
    labels, inv = np.unique(line, return_inverse=True)
    total = np.bincount(inv.reshape(-1), weights=np.linalg.norm(xi, axis=1))
    spacing = np.minimum(model.case.transport.node_spacing, total[inv.reshape(-1)] / MIN_NODES)
    spacing = np.where(pinned, 0.0, spacing)
    return regular_nodes(x, xi, b, spacing, previous, line, pinned)
