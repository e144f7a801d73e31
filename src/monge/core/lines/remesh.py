r"""Split, merge and removal of monopoles: the remeshing fall-back (ours).

docs/theory.md §6.9.  :func:`remesh` is the fall-back where the lines cannot be recovered (the
re-spacing of :mod:`monge.core.lines.respace` needs them): it splits monopoles whose length
|xi_a| exceeds ``max_spacing`` into two halves that follow the line (at
x_a -+ xi_a/4 + |xi_a|^2 k/16, turned by -+ |xi_a| k/4, k the curvature vector from the
neighbours), and merges a monopole shorter than ``min_spacing`` with its nearest neighbour on
the same line (same multiplicity, same sense) into one at their length-weighted centre
carrying xi_a + xi_c.  Both conserve sum_a b_a (x) xi_a, and a split also conserves the
slipped-area moment sum_a xi_a x x_a (hence, for dislocations, the work of a uniform stress).
A line that has shrunk below four monopoles or ``collapse_length`` (a collapsed loop) is
removed; its content (zero for a closed loop, up to the truncation of its transport) goes to
the nearest monopole of its Burgers vector left, so that sum b (x) xi stays exact; only where
there is none is it lost, and reported.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from monge.core.lines.order import line_order
from monge.core.lines.stencil import multiplicity_classes, unit_rows
from monge.core.neighbors import range_search

__all__ = ["RemeshStats", "close_lines", "drop_lines", "remesh"]

# close_lines closes a line open by at most this fraction of its free length (each element then
# turns by at most ~3 degrees; the emitted loops of examples/frank_read_emission.toml are open
# by 4e-3 of it at their pinch-offs)
MAX_CLOSING = 0.05
MAX_SPLIT_ROUNDS = 20  # a monopole longer than 2^20 max_spacing is not split to the end


@dataclass(frozen=True)
class RemeshStats:
    """What one :func:`remesh` did: monopoles split and merged, monopoles removed with their
    collapsed lines, and |sum b (x) xi| of the removed monopoles."""

    splits: int = 0
    merges: int = 0
    removed: int = 0
    removed_content: float = 0.0


def _curvature(x, xi, b, line, pinned=None):
    """Curvature vector dt/ds at every monopole from its neighbours along the line (zero where
    the line order is ambiguous)."""
    succ = line_order(x, xi, b, line, pinned)
    pred = np.full(succ.shape[0], -1, dtype=np.int64)
    ok = succ >= 0
    pred[succ[ok]] = np.flatnonzero(ok)
    t, length = unit_rows(xi)
    both = (succ >= 0) & (pred >= 0)
    if pinned is not None:  # a pinned neighbour's line element says nothing of the curvature
        pin = np.asarray(pinned, bool)
        both &= ~pin[np.maximum(succ, 0)] & ~pin[np.maximum(pred, 0)]
    kappa = np.zeros_like(x)
    if np.any(both):
        a = np.flatnonzero(both)
        n, p = succ[a], pred[a]
        ds = length[a] + 0.5 * (length[n] + length[p])
        kappa[a] = (t[n] - t[p]) / ds[:, None]
        kappa[a] -= np.einsum("ai,ai->a", kappa[a], t[a])[:, None] * t[a]  # normal part
    return kappa


def _split(x, xi, arrays, max_spacing, b=None, line=None, pinned=None):
    """Split every monopole longer than ``max_spacing`` into two halves that follow the line.

    With the curvature vector k of the line at x (from the neighbours along it) and
    l = |xi|, t = xi/l, the halves are x -+ (l/4) t + (l^2/16) k with line elements
    (l/2)(t -+ (l/4) k): tangent to the line where they sit (a split along the chord leaves
    their line elements rotated by -+ l k/4 from the line, an odd-even pattern in the
    tangents that the smooth transport map can never remove), and still conserving
    sum xi and the slipped-area moment sum xi x x exactly (the l^2/16 offset is what makes
    the second hold).
    """
    length = np.linalg.norm(xi, axis=1)
    big = length > max_spacing
    if not np.any(big):
        return x, xi, arrays, 0
    keep = ~big
    if b is not None:
        kappa = _curvature(x, xi, b, line, pinned)[big]
    else:
        kappa = np.zeros((int(big.sum()), 3))
    lb = length[big][:, None]
    half = 0.5 * xi[big]
    turn = 0.125 * lb * lb * kappa  # (l/2)(l/4) k
    off = 0.0625 * lb * lb * kappa
    xs = [x[keep], x[big] - 0.5 * half + off, x[big] + 0.5 * half + off]
    xis = [xi[keep], half - turn, half + turn]
    new_arrays = {k: np.concatenate([v[keep], v[big], v[big]]) for k, v in arrays.items()}
    return np.concatenate(xs), np.concatenate(xis), new_arrays, int(big.sum())


def _split_long(x, xi, arrays, max_spacing):
    """Split until no monopole is longer than ``max_spacing``; the number of splits."""
    splits = 0
    for _ in range(MAX_SPLIT_ROUNDS):
        x, xi, arrays, n = _split(x, xi, arrays, max_spacing, arrays["_b"], arrays["_line"],
                                  arrays["_pin"])
        splits += n
        if n == 0:
            break
    return x, xi, arrays, splits


def _merge_short(x, xi, arrays, min_spacing, max_spacing):
    """Merge every free monopole shorter than ``min_spacing`` with its nearest neighbour on
    the same line (same class, same sense): greedy, shortest first, each monopole at most once.
    ``x``, ``xi`` and the ``arrays`` are changed in place before the merged ones are dropped."""
    m = x.shape[0]
    length = np.linalg.norm(xi, axis=1)
    small = np.flatnonzero((length < min_spacing) & ~arrays["_pin"])
    merges = 0
    if small.size:
        cls, _ = multiplicity_classes(arrays["_b"])
        t = xi / np.where(length > 0, length, 1.0)[:, None]
        indptr, indices = range_search(x[small], x, 2.0 * max_spacing)
        used = np.zeros(m, bool)
        alive = np.ones(m, bool)
        for i in np.argsort(length[small], kind="stable"):
            a = int(small[i])
            if used[a]:
                continue
            nb = indices[indptr[i]:indptr[i + 1]]
            nb = nb[(nb != a) & ~used[nb] & ~arrays["_pin"][nb] & (cls[nb] == cls[a])
                    & (arrays["_line"][nb] == arrays["_line"][a])]
            nb = nb[(t[nb] @ t[a]) > 0.0]
            if nb.size == 0:
                continue
            c = int(nb[np.argmin(np.linalg.norm(x[nb] - x[a], axis=1))])
            new_xi = xi[a] + xi[c]
            if np.linalg.norm(new_xi) > max_spacing:
                continue
            la, lc = length[a], length[c]
            x[c] = (la * x[a] + lc * x[c]) / (la + lc) if la + lc > 0 else 0.5 * (x[a] + x[c])
            src = a if la > lc else c
            for key, v in arrays.items():
                if key != "_b":
                    v[c] = v[src]
            xi[c] = new_xi
            used[a] = used[c] = True
            alive[a] = False
            merges += 1
        x, xi = x[alive], xi[alive]
        arrays = {k: v[alive] for k, v in arrays.items()}
    return x, xi, arrays, merges


def _remove_collapsed(x, xi, arrays, collapse_length):
    """Remove the lines left with fewer than four monopoles, or free ones shorter than
    ``collapse_length`` in all (:func:`drop_lines`: their content goes to the nearest line);
    the number removed and |sum b (x) xi| of what was lost."""
    labels, inverse, counts = np.unique(arrays["_line"], return_inverse=True,
                                        return_counts=True)
    inverse = inverse.reshape(-1)
    total = np.bincount(inverse, weights=np.linalg.norm(xi, axis=1), minlength=labels.size)
    pin = np.bincount(inverse, weights=arrays["_pin"].astype(float), minlength=labels.size)
    gone = (counts < 4) | ((total < collapse_length) & (pin == 0))
    if not np.any(gone):
        return x, xi, arrays, 0, 0.0
    b = arrays.pop("_b")
    x, b, xi, arrays, removed, lost = drop_lines(x, b, xi, arrays, inverse, gone[inverse],
                                               arrays["_pin"])
    arrays["_b"] = b
    return x, xi, arrays, removed, lost


def drop_lines(x, b, xi, arrays, lab, dead, held):
    """Remove the monopoles ``dead``, whole lines (groups of the labels ``lab``), with the
    per-monopole ``arrays``; (x, b, xi, arrays, removed, |content lost|).  ``held``: the
    pinned monopoles (a mask), which take no content while a free one is left.

    What a group carries, its sum xi (zero for a closed loop up to the truncation of its
    transport), goes to a surviving monopole of its Burgers vector, so that the content
    stays exact; only where there is none is it lost (reported). It goes to the group that
    it closes, where one is open by about the opposite (the bridge of a reconnection that
    joined no line: a Frank-Read source's emitted loop stayed open by the bridge at its
    pinch-off, 1-1.7 a, and the re-formed source closed past it by as much), else to the
    survivor nearest to *that* group. Pooling the removed clusters of a Burgers vector and
    giving their sum to the survivor nearest to the centre of all of them put two pieces torn
    off next to the two pins of a Frank-Read source (1.3 a of line) on its apex, 17 a from
    either, which then glided at 3.4 M tau b (benchmarks/bench_frank_read_activation.py,
    1.06 tau_HL, step 33)."""
    if not np.any(dead):
        return x, b, xi, arrays, 0, 0.0
    alive = ~dead
    cls, _ = multiplicity_classes(b)
    held = np.asarray(held, bool)
    xi = xi.copy()
    lost = np.zeros((3, 3))
    opens = {}  # per Burgers vector: each group's sum xi over its survivors of that vector
    for k in np.unique(lab[dead]):
        piece = lab == k
        first = int(np.flatnonzero(piece)[0])
        same = alive & (cls == cls[first])
        total = xi[piece].sum(axis=0)
        if cls[first] not in opens:
            opens[cls[first]] = np.zeros((int(lab.max()) + 1, 3))
            np.add.at(opens[cls[first]], lab[same], xi[same])
        open_ = opens[cls[first]]
        target = _closing_group(open_, np.unique(lab[same]), total)
        if target is not None:
            same &= lab == target
        # a free monopole takes it where there is one: a pinned one neither moves nor turns
        # (given the debris next to a Frank-Read source's pin, an inert arm's element grew
        # past max_spacing, was split into two tilted halves, and the line order then ran
        # from the arm through a chain of short pieces round the pin)
        rest = np.flatnonzero(same & ~held) if np.any(same & ~held) else np.flatnonzero(same)
        if rest.size:
            centre = x[piece].mean(axis=0)
            r = rest[np.argmin(np.linalg.norm(x[rest] - centre, axis=1))]
            xi[r] = xi[r] + total
            open_[lab[r]] += total
        else:
            lost += np.outer(b[first], total)
    kept = {k: np.asarray(v)[alive] for k, v in arrays.items()}
    return (x[alive], b[alive], xi[alive], kept, int(dead.sum()),
            float(np.linalg.norm(lost)))


def close_lines(xi: np.ndarray, b: np.ndarray, lab: np.ndarray, held: np.ndarray,
                rtol: float = 0.0) -> tuple[np.ndarray, float]:
    """Close the open lines (groups of the labels ``lab`` >= 0: cycles of the line order,
    open where |sum xi| > ``rtol`` x their length) on themselves, keeping each Burgers
    vector's content; (new xi, the largest |sum xi| of a line before).  ``held``: pinned
    monopoles (a mask), which are not changed; closed lines are left bitwise as they are.

    Why: a reconnection joins two lines by bridges that are chords between positions
    (:func:`monge.solvers.dislocations.measure.reconnect`), while the line elements pushed
    forward along the lines are not exactly the chords between their positions (the map
    carries x and xi separately, to its truncation error).  Each new line then carries the
    difference as an open content sum xi, opposite on the two lines that a reconnection
    joins: on examples/frank_read_emission.toml the emitted loop and the re-formed source
    were open by 0.07 a after the pinch-off and by 0.9 a after the annihilations at the cusps
    that followed, a spurious end of each line (a divergence of the current) that the weak
    closedness cannot see (the stencil's gradients are corrected until it vanishes).

    The correction is the least change in the metric sum_a |dxi_a|^2 / |xi_a| over the free
    monopoles of a line that closes it: dxi_a = -c_k |xi_a| / L_k, L_k the free length of line
    k, with c_k = O_k - w_k sum_j O_j (O_k its open content, w_k = L_k / sum_j L_j over the
    lines of one Burgers vector), so that the corrections sum to zero and the content stays
    exact (a line open by more than ``MAX_CLOSING`` of its free length is a piece out of
    order, and is left out); where the lines of a Burgers vector together are closed
    (sum_j O_j = 0 to round-off, what the transport keeps) each line is closed to round-off;
    where the balance is held by monopoles in no line (``lab`` < 0, left as they are, as are
    lines without a free monopole), the open lines share it by their lengths."""
    xi = np.array(xi, float, copy=True)
    lab = np.asarray(lab, np.int64)
    if xi.shape[0] == 0 or not np.any(lab >= 0):
        return xi, 0.0
    length = np.linalg.norm(xi, axis=1)
    cls, _ = multiplicity_classes(b)
    n = int(lab.max()) + 1
    inline = lab >= 0
    free = inline & ~np.asarray(held, bool)
    widest = 0.0
    for c in np.unique(cls[inline]):
        sel = inline & (cls == c)
        open_ = np.zeros((n, 3))
        np.add.at(open_, lab[sel], xi[sel])
        lfree = np.bincount(lab[sel & free], weights=length[sel & free], minlength=n)
        ltot = np.bincount(lab[sel], weights=length[sel], minlength=n)
        groups = np.unique(lab[sel])
        gap = np.linalg.norm(open_[groups], axis=1)
        # a cycle open by a sizeable part of its length is not a line with a discretisation
        # error but a piece out of order (two or three monopoles at a cusp, open by 0.9 a):
        # closing it would turn its elements by tens of degrees
        keep = ((lfree[groups] > 0) & (gap > rtol * ltot[groups])
                & (gap <= MAX_CLOSING * lfree[groups]))
        groups, gap = groups[keep], gap[keep]
        if groups.size == 0:
            continue
        widest = max(widest, float(gap.max()))
        w = lfree[groups] / lfree[groups].sum()
        corr = np.zeros((n, 3))
        corr[groups] = open_[groups] - np.outer(w, open_[groups].sum(axis=0))
        take = np.flatnonzero(sel & free)
        take = take[np.isin(lab[take], groups)]
        xi[take] -= corr[lab[take]] * (length[take] / lfree[lab[take]])[:, None]
    return xi, widest


def _closing_group(open_, cand, total) -> int | None:
    """The group among ``cand`` whose open content (``open_``, sum xi per group) the removed
    content ``total`` cancels by at least half of |total|, the one it cancels most; None where
    there is none (closed groups: a piece of a closed configuration then goes to its
    nearest)."""
    if cand.size == 0:
        return None
    gain = np.linalg.norm(open_[cand], axis=1) - np.linalg.norm(open_[cand] + total, axis=1)
    best = int(np.argmax(gain))
    return int(cand[best]) if gain[best] > 0.5 * np.linalg.norm(total) else None


def remesh(
    x: np.ndarray,
    b: np.ndarray,
    xi: np.ndarray,
    arrays: dict[str, np.ndarray],
    *,
    max_spacing: float,
    min_spacing: float,
    collapse_length: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray], RemeshStats]:
    """Split long and merge short monopoles, conserving sum_a b_a (x) xi_a.

    ``arrays`` are further per-monopole arrays carried along (copied on a split, taken from
    the longer monopole on a merge).  Two keys are understood: ``"pinned"`` (bool; pinned
    monopoles are never merged) and ``"line"`` (int labels of the lines or loops; only
    monopoles of one line merge, and a line left with fewer than four monopoles, or shorter
    than ``collapse_length`` in all, is removed: a collapsed loop).
    Returns (x, b, xi, arrays, stats); the order of the monopoles changes.

    >>> from monge.core.lines.curves import circular_loop
    >>> x, b, xi = circular_loop([0, 0, 0], [0, 0, 1], 3.0, [1.0, 0, 0], 12)
    >>> x2, b2, xi2, _, st = remesh(x, b, xi, {}, max_spacing=1.0, min_spacing=0.3)
    >>> st.splits, bool(np.allclose(b2.T @ xi2, b.T @ xi, atol=1e-14))
    (12, True)
    """
    if not 0 < min_spacing < 0.5 * max_spacing:
        raise ValueError("need 0 < min_spacing < max_spacing / 2")
    m = x.shape[0]
    x = np.array(x, dtype=np.float64)
    xi = np.array(xi, dtype=np.float64)
    arrays = {k: np.array(v) for k, v in arrays.items()}
    arrays["_b"] = np.array(b, dtype=np.float64)
    pinned = arrays["pinned"] if "pinned" in arrays else np.zeros(m, bool)
    line = arrays["line"] if "line" in arrays else np.zeros(m, np.int64)
    arrays["_pin"] = np.asarray(pinned, bool)
    arrays["_line"] = np.asarray(line, np.int64)
    x, xi, arrays, splits = _split_long(x, xi, arrays, max_spacing)
    x, xi, arrays, merges = _merge_short(x, xi, arrays, min_spacing, max_spacing)
    x, xi, arrays, removed, content = _remove_collapsed(x, xi, arrays, collapse_length)
    b = arrays.pop("_b")
    arrays.pop("_pin")
    arrays.pop("_line")
    return x, b, xi, arrays, RemeshStats(splits, merges, removed, content)
