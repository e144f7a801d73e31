r"""Remeshing and topology changes on the dislocation measure, with no line connectivity.

The line-free scheme (``[transport] scheme = "line-free"``; docs/theory.md §6.2, §6.9,
docs/dislocations.md "Line-free scheme") keeps only the measure
alpha = sum_a b_a (x) xi_a delta_{x_a}.  Every operation here is a local rewriting of a few
monopoles that leaves sum_a b_a (x) xi_a unchanged (to round-off: the new line elements are sums
and differences of the old ones and of position differences), found by a range search over the
monopoles and decided by the measure alone (Burgers vector, line element, distance):

- :func:`split_long`: a monopole longer than max_spacing becomes two halves that follow the
  line, x -+ (l/4) t + (l^2/16) k with line elements (l/2)(t -+ (l/4) k), the curvature vector
  k estimated from the tangents of the neighbouring monopoles of one Burgers vector and sense
  (a local least-squares slope, no curve fitted, no order);
- :func:`merge_short`: a monopole shorter than min_spacing merges with its nearest neighbour of
  one Burgers vector and about the same sense, into b (x) (xi_a + xi_c) at the length-weighted
  centre (coarsening: Deffo, Ariza & Ortiz, JMPS 122 (2019) 566, sum b (x) xi);
- :func:`reconnect`: two monopoles of one Burgers vector and opposite sense (t_a . t_c below
  :data:`RECONNECT_SENSE`, b (x) xi_a ~ -b (x) xi_c) closer than the capture radius annihilate.
  Their sum b (x) (xi_a + xi_c) is kept as two *bridges* that join the four loose ends
  crosswise,
  xi_1 = (x_c - x_a) + rho/2 at (x_a + x_c)/2 - (xi_a - xi_c)/4 and
  xi_2 = (x_a - x_c) + rho/2 at (x_a + x_c)/2 + (xi_a - xi_c)/4, rho = xi_a + xi_c: the
  cut-and-reconnect of two antiparallel lines (annihilation of the cancelled pieces,
  reconnection of what is left), with xi_1 + xi_2 = rho exactly in exact arithmetic.  For two
  lines that meet at an angle (the two branches of a cusp that closes, t_a . t_c = -0.5 at
  60 degrees) the same rewriting is the exchange of partners of the collision of two segments
  of one Burgers vector in DD codes (V. V. Bulatov & W. Cai, *Computer Simulations of
  Dislocations*, OUP 2006, §10.4).  A pair reconnects only when its separation is below its
  mean length (:data:`PAIR_SEPARATION`) and its two bridges would not reconnect back (they
  would be a pair of opposite sense closer than their mean length), so that no rewriting is
  undone by the next;
- :func:`zip_junctions`: two monopoles of Burgers vectors b1 != +-b2 and about parallel lines
  closer than the capture radius zip into a junction b3 = b1 + s b2 (s = sign t1.t2) when Frank's
  rule says it lowers the energy, |b3|^2 < |b1|^2 + |b2|^2 (F. C. Frank, Physica 15 (1949) 131;
  Hirth & Lothe, Theory of Dislocations, 2nd ed. 1982, §10-2: the line energy is about
  mu b^2 per length); the junction monopole carries b3 (x) xi_m (xi_m = (xi_1 + s xi_2)/2) and the
  two remainders b1 (x) (xi_1 - xi_m) and s b2 (x) (s xi_2 - xi_m), so the content is unchanged;
- :func:`remove_collapsed`: clusters of monopoles of one Burgers vector (monopoles within
  2 max_spacing of each other), free of pins and shorter than the collapse length in all (a
  collapsed loop, or debris of fewer than four monopoles), are removed; each one's sum of line
  elements goes to the monopole of its Burgers vector left nearest to it, so the content is
  exact.
  Open clusters of a Burgers vector joined to others at junctions (a junction segment, alone of
  its Burgers vector, or an arm ending on one) are not debris and stay.  After a junction the
  transport closes the columns of the junction group on sum_a b_a W_ac
  (:func:`monge.core.lines.closure.junction_groups`), so the content stays exact through it.

Burgers vectors are kept in a canonical sign (:func:`canonical`: first non-zero component
positive, xi flipped with it; b (x) xi, the energy and the glide plane are unchanged), so that
lines of opposite sign are lines of one Burgers vector with opposite line elements.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.sparse.linalg import splu
from scipy.spatial import cKDTree

from monge.core.lines import multiplicity_classes
from monge.core.lines.closure import junction_groups
from monge.core.lines.remesh import drop_lines
from monge.core.neighbors import range_search

__all__ = [
    "ANTIPARALLEL",
    "MeasureStats",
    "canonical",
    "clusters",
    "hold_open",
    "merge_short",
    "outside_sphere",
    "remesh_measure",
    "reconnect",
    "remove_collapsed",
    "resync_positions",
    "smooth_line_elements",
    "split_long",
    "zip_junctions",
]

ANTIPARALLEL = -0.8  # t_a . t_c below this: opposite sense (within ~37 degrees)
PARALLEL = 0.8  # |t_a . t_c| above this: about parallel lines (junctions)
# Two lines of one Burgers vector reconnect where they meet at more than ~107 degrees: at the
# cusp of a loop that a Frank-Read source has just emitted the two branches close at 60-120
# degrees to each other, and with ANTIPARALLEL (37 degrees) they passed through each other
# instead (line-free, L = 20 a at 1.4 tau_HL, 0.4 a spacing: the cusp crossed itself at
# t ~ 2 150 into a figure eight whose small lobe then grew, docs/dislocations.md "Emission")
RECONNECT_SENSE = -0.3
# a pair reconnects closer than PAIR_SEPARATION (l_a + l_c), its mean length: the bridges then
# stand one mean length apart and are about as long as the pair's separation, so they do not
# pair again (also checked, for pairs at an angle); with a quarter, the branches of a closing
# cusp stepped through each other between two remeshings (they approach by ~0.3 a a step)
PAIR_SEPARATION = 0.5
# remainders below TINY min_spacing (of bridges that cancel, at the tip of a cusp) are folded
# into their nearest monopole whatever its sense: that turns it by at most ~3 degrees.  With
# 1e-3, two remainders of 0.003 a were left at the cusps of two coalesced loops, off every line
TINY = 0.05
MERGE_SENSE = -0.3  # a short monopole merges with a neighbour within ~107 degrees (a bridge
# across a reconnection stands at 90 degrees to the lines it joins)


@dataclass(frozen=True)
class MeasureStats:
    """What one :func:`remesh_measure` did."""

    splits: int = 0
    merges: int = 0
    removed: int = 0
    removed_content: float = 0.0
    annihilations: int = 0
    junctions: int = 0


def canonical(b: np.ndarray, xi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(b, xi) with every b in its canonical sign (first non-zero component positive) and xi
    flipped with it: b (x) xi unchanged, exactly."""
    b = np.array(b, dtype=np.float64)
    xi = np.array(xi, dtype=np.float64)
    if b.shape[0] == 0:
        return b, xi
    nz = np.argmax(b != 0.0, axis=1)
    flip = b[np.arange(b.shape[0]), nz] < 0
    b[flip] *= -1.0
    xi[flip] *= -1.0
    return b, xi


@nb.njit(cache=True)
def _greedy(first, second, m):
    """Accept candidate pairs in the given (priority) order, each monopole at most once."""
    used = np.zeros(m, np.bool_)
    keep = np.zeros(first.shape[0], np.bool_)
    for k in range(first.shape[0]):
        a = first[k]
        c = second[k]
        if a == c or used[a] or used[c]:
            continue
        used[a] = True
        used[c] = True
        keep[k] = True
    return keep


def _pairs(x, radius, sel=None):
    """Candidate pairs (a, c), a < c, within ``radius``, and their distances; ``sel`` limits
    the first of each pair to those monopoles."""
    m = x.shape[0]
    src = np.arange(m) if sel is None else np.asarray(sel, np.int64)
    if m == 0 or src.size == 0:
        e = np.zeros(0, np.int64)
        return e, e, np.zeros(0)
    indptr, indices = range_search(x[src], x, radius)
    a = np.repeat(src, np.diff(indptr))
    c = indices
    keep = a != c
    if sel is None:
        keep &= a < c
    a, c = a[keep], c[keep]
    return a, c, np.linalg.norm(x[c] - x[a], axis=1)


def _units(xi):
    length = np.linalg.norm(xi, axis=1)
    return xi / np.where(length > 0, length, 1.0)[:, None], length


def _take(arrays: dict, idx: np.ndarray) -> dict:
    return {k: v[idx] for k, v in arrays.items()}


def _concat(*parts: dict) -> dict:
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def _pairs_within(x, reach):
    """Every ordered pair (a, c) of monopoles within ``reach`` of each other (a == c included)."""
    indptr, c = range_search(x, x, reach)
    return np.repeat(np.arange(x.shape[0]), np.diff(indptr)), c


def _line_pairs(x, b, xi, reach, pairs=None):
    """Unit tangents and the ordered pairs (a, c) of monopoles of one Burgers vector and about
    the same sense (t_a . t_c > 0.5) within ``reach`` and 60 degrees of a's tangent, with their
    arc offsets s = t_a . (x_c - x_a): the neighbours along the line, found without any order
    (``pairs``: :func:`_pairs_within` at ``reach``, where the caller has it already)."""
    cls, _ = multiplicity_classes(b)
    t, _ = _units(xi)
    a, c = _pairs_within(x, reach) if pairs is None else pairs
    d = x[c] - x[a]
    s = np.einsum("ki,ki->k", d, t[a])
    ok = ((a != c) & (cls[a] == cls[c]) & (np.einsum("ki,ki->k", t[a], t[c]) > 0.5)
          & (np.abs(s) >= 0.5 * np.linalg.norm(d, axis=1)))
    return t, a[ok], c[ok], s[ok]


def _curvature(x, b, xi, reach):
    """Curvature vector dt/ds at every monopole: the least-squares slope of the neighbours'
    tangents against their arc offset s_c = t_a . (x_c - x_a), over monopoles of one Burgers
    vector and about the same sense within ``reach`` and 60 degrees of the tangent; zero where
    there are no neighbours on both sides."""
    m = x.shape[0]
    kappa = np.zeros_like(x)
    if m < 3:
        return kappa
    t, a, c, s = _line_pairs(x, b, xi, reach)
    ss = np.bincount(a, weights=s * s, minlength=m)
    ahead = np.bincount(a, weights=(s > 0).astype(float), minlength=m)
    behind = np.bincount(a, weights=(s < 0).astype(float), minlength=m)
    num = np.zeros_like(x)
    dt = t[c] - t[a]
    for k in range(3):
        num[:, k] = np.bincount(a, weights=dt[:, k] * s, minlength=m)
    good = (ahead > 0) & (behind > 0) & (ss > 0)
    kappa[good] = num[good] / ss[good, None]
    kappa -= np.einsum("ai,ai->a", kappa, t)[:, None] * t  # its normal part
    return kappa


SPLIT_FROM = 2.0  # split_long: with a long monopole, the others of its cluster longer than
# SPLIT_FROM x min_spacing are halved with it.  0 (halve them all) ran the Frank-Read source of
# L = 40 a at 1.4 tau_HL identically to the step (the only ones left whole, the first four next
# to each pin, 0.42-0.58 a, give halves below min_spacing that merge back): the kink that tears
# it grows from a wave next to the pin that is there before the splits (docs/dislocations.md
# "the pinned corner")


def split_long(x, b, xi, arrays, max_spacing, min_spacing):
    """Split every free monopole longer than ``max_spacing`` (and with it the others of its
    cluster longer than 2 min_spacing) into two halves that follow the line (the rule of
    docs/theory.md §6.9 with the curvature from the measure): conserves sum xi and sum xi x x
    exactly."""
    splits = 0
    for _ in range(20):
        length = np.linalg.norm(xi, axis=1)
        big = (length > max_spacing) & ~arrays["pinned"]
        if not np.any(big):
            break
        # a line whose monopoles split one by one is left with long and short ones side by
        # side, an uneven pattern of nodes along which the transport has spurious modes of
        # negative stiffness (docs/dislocations.md "Long runs"); so, where one monopole is
        # too long, every monopole of its cluster that can be halved (longer than twice
        # min_spacing) is halved with it, and the lengths keep varying smoothly
        lab = clusters(x, b, 2.0 * max_spacing)
        hot = np.zeros(int(lab.max()) + 1, bool)
        hot[lab[big]] = True
        big |= hot[lab] & (length > SPLIT_FROM * min_spacing) & ~arrays["pinned"]
        kappa = _curvature(x, b, xi, 2.5 * max_spacing)[big]
        lb = length[big][:, None]
        half = 0.5 * xi[big]
        turn = 0.125 * lb * lb * kappa
        off = 0.0625 * lb * lb * kappa
        keep = ~big
        x = np.concatenate([x[keep], x[big] - 0.5 * half + off, x[big] + 0.5 * half + off])
        xi = np.concatenate([xi[keep], half - turn, half + turn])
        b = np.concatenate([b[keep], b[big], b[big]])
        idx = np.concatenate([np.flatnonzero(keep), np.flatnonzero(big), np.flatnonzero(big)])
        arrays = _take(arrays, idx)
        splits += int(big.sum())
    return x, b, xi, arrays, splits


def merge_short(x, b, xi, arrays, min_spacing, max_spacing):
    """Merge every free monopole shorter than ``min_spacing`` with its nearest free neighbour
    of one Burgers vector and about the same sense (t.t > -0.3), shortest first, each at most
    once, where the merged one is no longer than ``max_spacing``: b (x) (xi_a + xi_c) at the
    length-weighted centre."""
    t, length = _units(xi)
    pin = arrays["pinned"]
    short = np.flatnonzero((length < min_spacing) & ~pin)
    if short.size == 0:
        return x, b, xi, arrays, 0
    a, c, dist = _pairs(x, 2.0 * max_spacing, short)
    cls, _ = multiplicity_classes(b)
    ok = ((cls[a] == cls[c]) & ~pin[c] & (np.einsum("ki,ki->k", t[a], t[c]) > MERGE_SENSE)
          & (np.linalg.norm(xi[a] + xi[c], axis=1) <= max_spacing))
    a, c, dist = a[ok], c[ok], dist[ok]
    order = np.lexsort((dist, length[a]))
    a, c = a[order], c[order]
    keep = _greedy(a, c, x.shape[0])
    a, c = a[keep], c[keep]
    if a.size == 0:
        return x, b, xi, arrays, 0
    la, lc = length[a], length[c]
    x = x.copy()
    xi = xi.copy()
    x[c] = (la[:, None] * x[a] + lc[:, None] * x[c]) / (la + lc)[:, None]
    xi[c] = xi[a] + xi[c]
    src = np.where(la > lc, a, c)
    arrays = {k: v.copy() for k, v in arrays.items()}
    for v in arrays.values():
        v[c] = v[src]
    alive = np.ones(x.shape[0], bool)
    alive[a] = False
    return x[alive], b[alive], xi[alive], _take(arrays, alive), int(a.size)


def reconnect(x, b, xi, arrays, capture):
    """Annihilate pairs of free monopoles of one Burgers vector and opposite sense closer than
    ``capture`` and than their mean length, each replaced by the two bridges of the module
    docstring (nearest pairs first).  Returns (..., the number of pairs)."""
    t, length = _units(xi)
    pin = arrays["pinned"]
    a, c, dist = _pairs(x, capture)
    if a.size == 0:
        return x, b, xi, arrays, 0
    cls, _ = multiplicity_classes(b)
    ok = ((cls[a] == cls[c]) & ~pin[a] & ~pin[c]
          & (np.einsum("ki,ki->k", t[a], t[c]) < RECONNECT_SENSE)
          & (dist < PAIR_SEPARATION * (length[a] + length[c])))
    a, c, dist = a[ok], c[ok], dist[ok]
    # the two bridges of each candidate (module docstring); not where they would be such a
    # pair themselves (the next pass would undo it)
    rho, gap = xi[a] + xi[c], x[c] - x[a]
    b1, b2 = gap + 0.5 * rho, -gap + 0.5 * rho
    l1, l2 = np.linalg.norm(b1, axis=1), np.linalg.norm(b2, axis=1)
    sense = np.einsum("ki,ki->k", b1, b2) / np.maximum(l1 * l2, np.finfo(float).tiny)
    apart = 0.5 * np.linalg.norm(xi[a] - xi[c], axis=1)
    undo = (sense < RECONNECT_SENSE) & (apart < PAIR_SEPARATION * (l1 + l2)) & (apart < capture)
    order = np.flatnonzero(~undo)[np.argsort(dist[~undo], kind="stable")]
    a, c, b1, b2 = a[order], c[order], b1[order], b2[order]
    keep = _greedy(a, c, x.shape[0])
    a, c, b1, b2 = a[keep], c[keep], b1[keep], b2[keep]
    if a.size == 0:
        return x, b, xi, arrays, 0
    mid = 0.5 * (x[a] + x[c])
    along = 0.25 * (xi[a] - xi[c])
    bx = np.concatenate([mid - along, mid + along])
    bxi = np.concatenate([b1, b2])
    owner = np.concatenate([a, c])
    bx, bxi, owner = _cancel_inner_bridges(bx, bxi, owner, 0.25 * (length[a] + length[c]))
    alive = np.ones(x.shape[0], bool)
    alive[a] = alive[c] = False
    new_x = np.concatenate([x[alive], bx])
    new_xi = np.concatenate([xi[alive], bxi])
    new_b = np.concatenate([b[alive], b[owner]])
    idx = np.concatenate([np.flatnonzero(alive), owner])
    return new_x, new_b, new_xi, _take(arrays, idx), int(a.size)


def _cancel_inner_bridges(bx, bxi, owner, half):
    """Where neighbouring pairs along two antiparallel lines annihilate in one pass, the
    bridge ahead of one pair and the bridge behind the next stand at one place with opposite
    line elements: sum each such couple into one monopole (a remainder of the size of the
    change of the gap from pair to pair, folded into the lines by the merges), so that only
    the bridges at the ends of the annihilated stretch join lines."""
    k = bx.shape[0] // 2
    if k < 2:
        return bx, bxi, owner
    radius = np.concatenate([half, half])
    i, j, dist = _pairs(bx, float(radius.max()))
    t, _ = _units(bxi)
    ok = ((np.einsum("ki,ki->k", t[i], t[j]) < ANTIPARALLEL)
          & (dist < 0.5 * np.minimum(radius[i], radius[j])))
    i, j, dist = i[ok], j[ok], dist[ok]
    order = np.argsort(dist, kind="stable")
    i, j = i[order], j[order]
    keep = _greedy(i, j, bx.shape[0])
    i, j = i[keep], j[keep]
    if i.size == 0:
        return bx, bxi, owner
    bx = bx.copy()
    bxi = bxi.copy()
    bx[i] = 0.5 * (bx[i] + bx[j])
    bxi[i] = bxi[i] + bxi[j]
    alive = np.ones(bx.shape[0], bool)
    alive[j] = False
    return bx[alive], bxi[alive], owner[alive]


def frank_favourable(b1: np.ndarray, b2: np.ndarray) -> np.ndarray:
    """Frank's rule for b1 + b2 -> b3: the junction lowers the line energy (~ mu b^2 per
    length) when |b1 + b2|^2 < |b1|^2 + |b2|^2, i.e. b1 . b2 < 0 (Frank 1949; Hirth & Lothe
    §10-2).

    >>> s3 = 3 ** 0.5
    >>> frank_favourable(np.array([[1, 1, 1]]) / s3, np.array([[1, -1, -1]]) / s3).tolist()
    [True]
    """
    b3 = b1 + b2
    return np.einsum("ai,ai->a", b3, b3) < (np.einsum("ai,ai->a", b1, b1)
                                            + np.einsum("ai,ai->a", b2, b2)) * (1 - 1e-12)


def zip_junctions(x, b, xi, arrays, capture):
    """Zip pairs of free monopoles of different Burgers vectors on about parallel lines closer
    than ``capture`` into junction monopoles where Frank's rule favours it (module
    docstring).  Returns (..., the number of junction monopoles formed)."""
    t, length = _units(xi)
    pin = arrays["pinned"]
    a, c, dist = _pairs(x, capture)
    if a.size == 0:
        return x, b, xi, arrays, 0
    cls, _ = multiplicity_classes(b)
    cos = np.einsum("ki,ki->k", t[a], t[c])
    s = np.where(cos < 0, -1.0, 1.0)
    b2 = s[:, None] * b[c]
    diff = cls[a] != cls[c]  # canonical signs: b_c != -b_a here
    ok = (diff & ~pin[a] & ~pin[c] & (np.abs(cos) > PARALLEL)
          & frank_favourable(b[a], b2))
    a, c, dist, s = a[ok], c[ok], dist[ok], s[ok]
    order = np.argsort(dist, kind="stable")
    a, c, s = a[order], c[order], s[order]
    keep = _greedy(a, c, x.shape[0])
    a, c, s = a[keep], c[keep], s[keep]
    if a.size == 0:
        return x, b, xi, arrays, 0
    # order each pair by its class so that b3 = b_first + s b_second is bitwise one vector for
    # every pair of the same two lines
    swap = cls[a] > cls[c]
    a, c = np.where(swap, c, a), np.where(swap, a, c)
    sb = s[:, None] * b[c]
    sxi = s[:, None] * xi[c]
    b3 = b[a] + sb
    xm = 0.5 * (xi[a] + sxi)
    b3, xim = canonical(b3, xm)
    r1 = xi[a] - xm
    r2 = sxi - xm
    keep_r1 = np.any(r1 != 0, axis=1)
    keep_r2 = np.any(r2 != 0, axis=1)
    alive = np.ones(x.shape[0], bool)
    alive[a] = alive[c] = False
    sb_c, r2_c = canonical(sb, r2)
    new_x = np.concatenate([x[alive], 0.5 * (x[a] + x[c]), x[a][keep_r1], x[c][keep_r2]])
    new_b = np.concatenate([b[alive], b3, b[a][keep_r1], sb_c[keep_r2]])
    new_xi = np.concatenate([xi[alive], xim, r1[keep_r1], r2_c[keep_r2]])
    idx = np.concatenate([np.flatnonzero(alive), a, a[keep_r1], c[keep_r2]])
    return new_x, new_b, new_xi, _take(arrays, idx), int(a.size)


def clusters(x, b, reach) -> np.ndarray:
    """Labels of the clusters of monopoles of one Burgers vector within ``reach`` of each
    other (connected components of that graph): the lines of the measure, found without any
    order."""
    m = x.shape[0]
    if m == 0:
        return np.zeros(0, np.int64)
    cls, _ = multiplicity_classes(b)
    a, c, _ = _pairs(x, reach)
    ok = cls[a] == cls[c]
    g = sp.csr_matrix((np.ones(int(ok.sum())), (a[ok], c[ok])), shape=(m, m))
    return connected_components(g, directed=False)[1].astype(np.int64)


def _junction_pieces(lab, b, xi, total) -> np.ndarray:
    """Per cluster: an open line (|sum xi| above 0.1 of its length) of a Burgers vector joined
    to others at junctions (core.lines.closure.junction_groups): a junction segment, or an arm
    ending on one.  It is short and may be alone of its Burgers vector (the [100] of a BCC
    junction), but it is not debris: removing it would open the network (its content has
    nowhere to go), so it stays."""
    nlab = total.shape[0]
    groups = junction_groups(b)
    cls, uniq = multiplicity_classes(b)
    pairs = np.unique(np.stack([groups, cls], 1), axis=0)
    multi = np.bincount(pairs[:, 0]) > 1
    if not np.any(multi):
        return np.zeros(nlab, bool)
    mixed_b = np.zeros(uniq.shape[0], bool)
    mixed_b[pairs[:, 1]] = multi[pairs[:, 0]]
    chord = np.zeros((nlab, 3))
    for k in range(3):
        chord[:, k] = np.bincount(lab, weights=xi[:, k], minlength=nlab)
    first = np.zeros(nlab, np.int64)  # a monopole of each cluster (one Burgers vector each)
    first[lab[::-1]] = np.arange(lab.shape[0])[::-1]
    return mixed_b[cls[first]] & (np.linalg.norm(chord, axis=1) > 0.1 * total)


def remove_collapsed(x, b, xi, arrays, collapse_length, reach, labels=None):
    """Remove clusters (:func:`clusters`) without pinned monopoles whose length is below
    ``collapse_length`` or that have fewer than four monopoles; (..., removed, |content|).
    ``labels`` (one per monopole) replace the clusters where given, -1 marking monopoles that
    stay whatever their group (the lines of the line-based scheme: its cycles)."""
    if x.shape[0] == 0:
        return x, b, xi, arrays, 0, 0.0
    if labels is None:
        lab, held = clusters(x, b, reach), np.asarray(arrays["pinned"], bool)
    else:
        lab, held = hold_open(labels, arrays["pinned"])
    length = np.linalg.norm(xi, axis=1)
    total = np.bincount(lab, weights=length)
    count = np.bincount(lab)
    pins = np.bincount(lab, weights=held.astype(float))
    gone = ((total < collapse_length) | (count < 4)) & (pins == 0)
    gone &= ~_junction_pieces(lab, b, xi, total)
    return drop_lines(x, b, xi, arrays, lab, gone[lab], arrays["pinned"])


def hold_open(labels, pinned) -> tuple[np.ndarray, np.ndarray]:
    """Line labels with -1 on the monopoles of no line (open pieces of the line-based scheme)
    as (labels, held): those monopoles join one group of their own, held like the pinned
    ones, so that nothing removes them as a whole line."""
    lab = np.asarray(labels, np.int64)
    held = np.asarray(pinned, bool) | (lab < 0)
    return np.where(lab < 0, lab.max(initial=-1) + 1, lab), held


def outside_sphere(x, lab, held, center, radius) -> np.ndarray:
    """Per monopole: its group of ``lab`` holds no monopole of ``held`` and lies wholly
    outside the sphere of ``radius`` about ``center`` (the loops a sink absorbs)."""
    if x.shape[0] == 0:
        return np.zeros(0, bool)
    lab = np.asarray(lab, np.int64)
    inside = np.linalg.norm(x - np.asarray(center, float), axis=1) <= radius
    n = int(lab.max()) + 1
    keep = np.bincount(lab, weights=(inside | held).astype(float), minlength=n) > 0
    return ~keep[lab]


def _absorb_tiny(x, b, xi, arrays, tiny):
    """Fold monopoles with |xi| below ``tiny`` (remainders of exact cancellations) into their
    nearest monopole of one Burgers vector, whatever its sense: the sum is exact; drop exact
    zeros."""
    length = np.linalg.norm(xi, axis=1)
    zero = length == 0
    if np.any(zero):
        x, b, xi = x[~zero], b[~zero], xi[~zero]
        arrays = _take(arrays, ~zero)
        length = length[~zero]
    small = np.flatnonzero((length < tiny) & ~arrays["pinned"])
    if small.size == 0:
        return x, b, xi, arrays
    cls, _ = multiplicity_classes(b)
    big = length >= tiny
    alive = np.ones(x.shape[0], bool)
    xi = xi.copy()
    for k in np.unique(cls[small]):  # one nearest-neighbour query per Burgers vector
        same = np.flatnonzero((cls == k) & big)
        if same.size == 0:
            continue
        a = small[cls[small] == k]
        c = same[cKDTree(x[same]).query(x[a], k=1)[1]]
        np.add.at(xi, c, xi[a])  # in the order of a, as one loop over them would
        alive[a] = False
    return x[alive], b[alive], xi[alive], _take(arrays, alive)


def _along(x, b, xi, pinned, reach, pairs=None):
    """Unit tangents and, per monopole, its nearest neighbour ahead and behind along its
    tangent (:func:`_line_pairs`: one Burgers vector, about its sense, within ``reach`` and
    60 degrees of the tangent; -1 where there is none), found without any line order; and
    the free monopoles that have both."""
    m = x.shape[0]
    t, a, c, sdist = _line_pairs(x, b, xi, reach, pairs)
    ahead = np.full(m, -1, np.int64)
    behind = np.full(m, -1, np.int64)
    best_a = np.full(m, np.inf)
    best_b = np.full(m, np.inf)
    fa, fb = sdist > 0, sdist < 0
    np.minimum.at(best_a, a[fa], sdist[fa])
    np.minimum.at(best_b, a[fb], -sdist[fb])
    hit_a = fa & (sdist == best_a[a])
    hit_b = fb & (-sdist == best_b[a])
    ahead[a[hit_a]] = c[hit_a]
    behind[a[hit_b]] = c[hit_b]
    live = (ahead >= 0) & (behind >= 0) & ~np.asarray(pinned, bool)
    return t, ahead, behind, live


RESYNC_TIE = 1e-9  # resync_positions: the weak tie of every free monopole to where it is, which
# fixes the translation of a line with no pin (and holds a monopole with no neighbour) and
# damps a wave of N monopoles by at most 1e-9 / (2 pi / N)^2: 1e-3 for N = 6 000


def resync_positions(x, b, xi, pinned, reach, rate):
    r"""Positions drawn towards the places their line elements give them, the line elements
    (and so the content sum_a b_a (x) xi_a) untouched.  The transport moves positions by the
    map N and line elements by its gradient W, which the column closure corrects where the
    line is uneven, so the two drift apart, and nothing else in the step brings them back.

    The neighbours along the line (:func:`_along`: one Burgers vector, about its sense,
    within ``reach`` and 60 degrees of the tangent; no line order) make links (a, c), c ahead
    of a, along which the line elements place c at x_a + (xi_a + xi_c)/2.  The positions that
    best satisfy every link at once, pinned monopoles held,

        min sum_links |x_c - x_a - (xi_a + xi_c)/2|^2 + RESYNC_TIE sum_free |x_a - x_a^0|^2,

    are one sparse solve of the links' graph Laplacian, and each free monopole moves by
    ``rate`` of the way there.  One local sweep (each monopole to the mean of what its two
    neighbours' links say, the rule until session 22) corrects a wave of k per spacing by
    only ~(k l)^2 of it: the smooth drift that a reconnection leaves between the positions and
    the line elements (0.5-0.8 a over the re-formed Frank-Read source's 66 a, against 0.1 a
    before the first pinch-off) stayed, and the second loop's front kinked from it
    (docs/dislocations.md "Emission on the line-free scheme").  Links that disagree with the
    positions by more than their mean length (two lines that happen to neighbour each other)
    are left out.  Positions and line elements that agree (chord midpoints and chords) are
    kept to round-off; a line with no pin keeps its centroid."""
    m = x.shape[0]
    if m < 3 or rate <= 0.0:
        return x
    pinned = np.asarray(pinned, bool)
    _t, ahead, behind, _live = _along(x, b, xi, pinned, reach)
    me = np.arange(m)
    i = np.concatenate([me[ahead >= 0], behind[behind >= 0]])
    j = np.concatenate([ahead[ahead >= 0], me[behind >= 0]])
    key = np.unique(i * m + j)
    i, j = key // m, key % m
    d = 0.5 * (xi[i] + xi[j])
    r = d - (x[j] - x[i])  # what each link asks of the positions
    mean = 0.5 * (np.linalg.norm(xi[i], axis=1) + np.linalg.norm(xi[j], axis=1))
    ok = ~(pinned[i] & pinned[j]) & (np.linalg.norm(r, axis=1) < mean)
    i, j, r = i[ok], j[ok], r[ok]
    if i.size == 0:
        return x
    free = np.flatnonzero(~pinned)
    col = np.full(m, -1, np.int64)
    col[free] = np.arange(free.size)
    k = np.arange(i.size)
    fi, fj = col[i] >= 0, col[j] >= 0
    D = sp.csr_matrix((np.concatenate([-np.ones(fi.sum()), np.ones(fj.sum())]),
                       (np.concatenate([k[fi], k[fj]]), np.concatenate([col[i[fi]], col[j[fj]]]))),
                      shape=(i.size, free.size))
    # the move dv of the free monopoles: (D^T D + tie I) dv = D^T r (the pinned ends are
    # fixed, so they enter only through r)
    A = (D.T @ D + RESYNC_TIE * sp.identity(free.size, format="csr")).tocsc()
    dv = splu(A, permc_spec="MMD_AT_PLUS_A").solve(np.asarray(D.T @ r))
    x = x.copy()
    x[free] += rate * dv
    return x


def _parallel(u, v):
    """Rows of ``u`` and ``v`` along one line (either sense), to 1e-9 of their lengths."""
    return (np.linalg.norm(np.cross(u, v), axis=1)
            <= 1e-9 * np.linalg.norm(u, axis=1) * np.linalg.norm(v, axis=1))


def smooth_line_elements(x, b, xi, pinned, reach, rate, normals=None):
    r"""Line elements drawn towards their neighbours' orientation, by exchanges that keep
    the content exact.  The transport cannot turn one monopole against its neighbours: its
    map is smooth over the support (about fifteen spacings at the support that holds a
    line-free source together), so an orientation that alternates along a smooth row of
    positions (a zigzag of the line elements, such as the bridges of a reconnection leave)
    is carried along and stretched, and where the spacing is below the core radius the
    elastic energy hardly sees it either; on the line-free Frank-Read source such a zigzag at
    its apex grew from 12 to 27 degrees in 400 time units after the first pinch-off and tore
    the second loop (docs/dislocations.md "Emission on the line-free scheme").

    So every free monopole a with free neighbours c+ and c- along its line (:func:`_along`)
    takes w l_a z_a, z_a = t_c+ + t_c- - 2 t_a (the second difference of the tangent), and
    each neighbour gives half of it back, w = ``rate`` / 8.  A Fourier mode of the
    orientation of wavenumber k (per spacing) is multiplied by 1 - rate sin^4(k/2): the
    alternation of period two goes in one pass at ``rate`` = 1, a period of four spacings loses
    a quarter, a wave of ten spacings 1 %; a line of constant curvature 1/R is changed by
    O(l (l/R)^2) only.  What one monopole takes its neighbours give, so sum_a b_a (x) xi_a is
    unchanged to round-off; pinned monopoles and the positions are not touched
    (:func:`resync_positions` then draws the positions to the new line elements).  With
    ``normals`` (the glide planes) a monopole takes only where it and both neighbours share
    one plane, so each glide plane keeps its content; none takes within ``reach`` of a line
    of another Burgers vector."""
    m = x.shape[0]
    if m < 3 or rate <= 0.0:
        return xi
    # where lines of another Burgers vector are near (a junction, or lines that cross) and
    # across a change of glide plane (a cross-slipped screw part: there the exchange turns line
    # elements out of their planes) it is left out.  Everywhere in
    # examples/bcc_grain_line_free_junction.toml it raised the stencil defect from 1e-6 to
    # 2e-3 by t = 150 and took five times the minimiser's iterations; with the first rule
    # only, its steps still took minutes past t = 180; with both, t = 200 in 112 s (96 s
    # without smoothing; measured on one shared core, docs/dislocations.md "Line-free as the
    # default")
    keep = ~np.asarray(pinned, bool)
    pairs = None
    if not _parallel(b, b[:1]).all():  # lines of more than one Burgers vector
        pairs = _pairs_within(x, reach)  # one range search for them and for _along
        a, c = pairs
        keep[a[~_parallel(b[a], b[c])]] = False
    t, ahead, behind, live = _along(x, b, xi, pinned, reach, pairs)
    live &= keep[np.maximum(ahead, 0)] & keep[np.maximum(behind, 0)] & keep
    if normals is not None:
        n = np.asarray(normals, float)
        for c in (ahead, behind):
            live &= _parallel(n, n[np.maximum(c, 0)])
    i = np.flatnonzero(live)
    if i.size == 0:
        return xi
    z = t[ahead[i]] + t[behind[i]] - 2.0 * t[i]
    take = (rate / 8.0) * np.linalg.norm(xi[i], axis=1)[:, None] * z
    xi = xi.copy()
    xi[i] += take
    np.subtract.at(xi, ahead[i], 0.5 * take)
    np.subtract.at(xi, behind[i], 0.5 * take)
    return xi


def remesh_measure(x, b, xi, arrays, *, max_spacing, min_spacing, capture, collapse_length,
                   junctions=True, annihilate=True):
    """One pass of the line-free remeshing: reconnections (annihilation; unless
    ``annihilate`` is False), junctions, splits, merges and removal of collapsed clusters, in
    that order; ``arrays`` (with ``"pinned"``) are carried along.  Returns (x, b, xi, arrays,
    stats)."""
    arrays = {k: np.asarray(v) for k, v in arrays.items()}
    ann = 0
    if annihilate:
        x, b, xi, arrays, ann = reconnect(x, b, xi, arrays, capture)
    nj = 0
    if junctions:
        x, b, xi, arrays, nj = zip_junctions(x, b, xi, arrays, capture)
    x, b, xi, arrays = _absorb_tiny(x, b, xi, arrays, TINY * min_spacing)
    x, b, xi, arrays, splits = split_long(x, b, xi, arrays, max_spacing, min_spacing)
    x, b, xi, arrays, merges = merge_short(x, b, xi, arrays, min_spacing, max_spacing)
    x, b, xi, arrays, removed, content = remove_collapsed(x, b, xi, arrays, collapse_length,
                                                         2.0 * max_spacing)
    return x, b, xi, arrays, MeasureStats(splits, merges, removed, content, ann, nj)
