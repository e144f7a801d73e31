"""The supports of the material points: which nodes each body's points see, and the reconnection
after a step (range search + LME shape functions, docs/theory.md §2.2, §2.8).

Bodies (``[[bodies]]``) keep their own nodes: the points of a body see only its nodes, so that
two bodies interact through contact (§5.12) and never through shared shape functions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from monge.core.neighbors import Connectivity
from monge.core.reconnection import (
    concatenate,
    expand_rows,
    gradient_norm,
    reconnect,
    restrict_rows,
)
from monge.core.shape import ShapeFunctionError, ShapeFunctions
from monge.core.transport import scatter
from monge.errors import NumericalError


@dataclass(frozen=True)
class Layout:
    """The bodies' share of the nodes and of the material points, and what their reconnection
    needs: the points' birth simplices and one range-search cache per body."""

    names: tuple[str, ...]  # per body, for the error messages
    node_slices: tuple[slice, ...]  # per body, slice of the nodes
    point_slices: tuple[slice, ...]  # per body, slice of the points
    elements: tuple  # per body, birth simplex of each point (body-local node ids), or None
    # Per body, the Verlet-list cache of the range search (a named cache object: it is
    # refreshed in place when the nodes have moved more than its skin).
    conns: tuple[Connectivity, ...]
    h0: float  # the initial spacing h
    gamma: float  # LME locality β h² (``discretization.gamma``)
    tol: float  # LME support tolerance
    dim: int


def _split(sf: ShapeFunctions, ns: slice, ps: slice) -> ShapeFunctions:
    """The block of one body (its points, its nodes) of the concatenated shape functions."""
    lo, hi = sf.indptr[ps.start], sf.indptr[ps.stop]
    return ShapeFunctions(sf.indptr[ps.start:ps.stop + 1] - lo, sf.indices[lo:hi] - ns.start,
                          sf.values[lo:hi], sf.gradients[lo:hi], sf.lam[ps],
                          ns.stop - ns.start)


def connect(layout: Layout, nodes: np.ndarray, node_h: np.ndarray, points: np.ndarray,
            lam: np.ndarray | None, previous: ShapeFunctions | None = None,
            debris: np.ndarray | None = None) -> ShapeFunctions:
    """New shape functions of every body's points on its own nodes (docs/theory.md §2.8:
    range search, then LME warm-started from ``lam`` and the ``previous`` supports);
    ``debris`` (bool per point) are eroded points, which no node interpolates any more (empty
    rows; §5.13)."""
    parts = []
    single = len(layout.node_slices) == 1
    for b, (ns, ps) in enumerate(zip(layout.node_slices, layout.point_slices, strict=True)):
        try:
            prev = None if previous is None else (previous if single
                                                  else _split(previous, ns, ps))
            elems = layout.elements[b]
            lam_b = None if lam is None else lam[ps]
            live = None
            if debris is not None and debris[ps].any():
                live = np.flatnonzero(~debris[ps])
                prev = None if prev is None else restrict_rows(prev, live)
                elems = None if elems is None else elems[live]
                lam_b = None if lam_b is None else lam_b[live]
            if live is not None and live.size == 0:
                part = ShapeFunctions(np.zeros(ps.stop - ps.start + 1, dtype=np.int64),
                                      np.zeros(0, dtype=np.int64), np.zeros(0),
                                      np.zeros((0, layout.dim)),
                                      np.zeros((ps.stop - ps.start, layout.dim)),
                                      ns.stop - ns.start)
            else:
                # compact: a step sweeps these rows some eight times (the transfers, the
                # gradients, the stress assembly, the time step's bound), and 28 % of the
                # Verlet candidates of a 3D cloud lie outside the support (docs/performance.md)
                part = reconnect(layout.conns[b], nodes[ns], node_h[ns],
                                 points[ps] if live is None else points[ps][live], elems,
                                 layout.h0, layout.gamma, layout.tol, lam_b, prev,
                                 compact=True)
                if live is not None:
                    part = expand_rows(part, live, ps.stop - ps.start)
            parts.append(part)
        except ShapeFunctionError as exc:
            raise NumericalError(f"body {layout.names[b]!r}: {exc}") from None
    return concatenate(parts)


def node_spacing(sf: ShapeFunctions, node_h: np.ndarray, volume: np.ndarray,
                 volume0: np.ndarray, h0: float, dim: int, adapt: bool) -> np.ndarray:
    """The nodal spacing for the next supports (``discretization.adapt_h``; else unchanged).

    The spacing follows the local expansion, h_a = h (Σ_p N_a V_p / Σ_p N_a V⁰_p)^{1/d}, so that
    γ = β h² stays the same relative to the local spacing where the flow compresses or expands
    (docs/theory.md §2.6). A ratio of two sums over the same support: the nodal volume Σ_p N_a V_p
    alone would grow with the width of N_a itself, a feedback that makes neighbouring nodes
    compete for volume (odd–even noise)."""
    if not adapt:
        return node_h
    both = scatter(sf, np.stack([volume, volume0], axis=1))
    ratio = np.where(both[:, 1] > 0, both[:, 0] / np.where(both[:, 1] > 0, both[:, 1], 1),
                     1.0)
    return h0 * np.clip(ratio, 0.01, 1e6) ** (1.0 / dim)


def resolved_length(ell_factor: np.ndarray | float, ell: np.ndarray,
                    sf: ShapeFunctions) -> np.ndarray:
    """The length each point resolves, ℓ_p = h g⁰_p/g_p with g_p = (Σ_a |∇N_a(x_p)|²)^½ of the
    supports ``sf`` and ``ell_factor`` = h g⁰_p (docs/theory.md §5.8): it shrinks where nodes
    crowd together in any direction. Debris (an empty row) keeps its old ``ell``."""
    gn = gradient_norm(sf)
    return np.divide(ell_factor, gn, out=ell.copy(), where=gn > 0)
