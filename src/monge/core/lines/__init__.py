r"""Lines as 1-currents: a cloud of monopoles, transported by a map built on some of them.

A line current (docs/theory.md §1.2, the row p = 1) is represented, after Deffo, Ariza & Ortiz
(JMPS 122 (2019) 566; docs/theory.md §6.2), by M *monopoles* a, each with a position x_a, a line
element xi_a (unit tangent times length) and a multiplicity b_a that the transport never
changes, with no connectivity::

    T = sum_a b_a (x) xi_a delta_{x_a}.

For a dislocation b_a is its Burgers vector; for a magnetic field line frozen into a flow it is
the flux the line carries.  ``b`` is any (M, k) array: this package is the geometry of the
current and knows nothing of what it stands for (no energy, no mobility).  Its parts:

- :mod:`~monge.core.lines.stencil`: the transport map phi(x) = x + sum_c u_c N_c(x) restricted
  to the lines (LME along each tangent) and the push-forward x_a' = phi(x_a),
  xi_a' = grad phi(x_a) xi_a through it (docs/theory.md §1.5, §6.4);
- :mod:`~monge.core.lines.closure`: the least-change corrections that make that map exact for
  affine motions and weakly closed, so that closed lines stay closed (§1.6, §6.4);
- :mod:`~monge.core.lines.order`: the lines recovered from the cloud (§6.9);
- :mod:`~monge.core.lines.nodes`: the monopoles that carry the map, evenly along each line;
- :mod:`~monge.core.lines.respace`: re-discretisation of a stretched line along the curve
  through its monopoles (§6.9);
- :mod:`~monge.core.lines.remesh`: the split / merge / removal fall-back (§6.9);
- :mod:`~monge.core.lines.curves`: monopoles on a circle and on a straight segment.

Example
-------
>>> import numpy as np
>>> x, b, xi = circular_loop([0, 0, 0], [0, 0, 1], 5.0, [2.0], 48)   # one scalar flux
>>> st = line_stencil(x, b, xi)
>>> rot = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])            # a quarter turn
>>> x1, xi1 = push_forward(st, x, xi, x[st.nodes] @ rot.T - x[st.nodes])
>>> bool(np.allclose(xi1, xi @ rot.T, atol=1e-12)), float(np.abs(b.T @ xi1).max()) < 1e-12
(True, True)
"""

from monge.core.lines.curves import circular_loop, plane_basis, straight_chain, unit
from monge.core.lines.nodes import regular_nodes, select_nodes
from monge.core.lines.order import cycles, line_order
from monge.core.lines.remesh import RemeshStats, remesh
from monge.core.lines.respace import respace
from monge.core.lines.stencil import (
    SHAPES,
    LineStencil,
    NodelessMonopole,
    closedness_residual,
    line_spacing,
    line_stencil,
    multiplicity_classes,
    push_forward,
    unit_rows,
    wildest_row,
)

__all__ = [
    "SHAPES",
    "LineStencil",
    "NodelessMonopole",
    "RemeshStats",
    "circular_loop",
    "closedness_residual",
    "cycles",
    "line_order",
    "line_spacing",
    "line_stencil",
    "multiplicity_classes",
    "plane_basis",
    "push_forward",
    "regular_nodes",
    "remesh",
    "respace",
    "wildest_row",
    "select_nodes",
    "straight_chain",
    "unit",
    "unit_rows",
]
