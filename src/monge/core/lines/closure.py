r"""Exact closure of a line stencil: least-change corrections of its weights (ours).

docs/theory.md §6.4 and §1.6.  Neither the line LME nor the Gaussian stencil is exact by itself
on curved, unevenly spaced lines:

* first-order consistency along the line, sum_c W_ac = 0 and sum_c W_ac (x_c - x_a) = xi_a,
  makes the xi update exact for every affine motion (translation, rotation, dilation): the
  LME stencil has it in the tangent direction only, the Gaussian not at all;
* weak closedness, R_c = sum_a b_a W_ac = 0 for every test function c (the divergence of the
  measure tested against the transport's own shape functions, eq. 1.3), is what makes the
  push-forward conserve the content sum_a b_a (x) xi_a exactly, since
  sum_a b_a (x) xi_a' = sum_a b_a (x) xi_a + sum_c R_c (x) u_c.  A symmetric loop has it by
  symmetry; a line that moved unevenly only up to the truncation error (R ~ 1e-4 to 1 for an
  uneven loop, see the tests).

:func:`closure_correction` corrects W to satisfy both exactly: W = W0 + dW with the smallest dW
in the N-weighted norm sum dW_k^2 / N_k over the stencil pattern (a least-change projection,
dW = N (alpha_a + beta_a.(x_c - x_a) + gamma_c) with Lagrange multipliers per row and column,
solved by a sparse factorisation).  The first-moment conditions are imposed in each row's
principal frame of the offsets, leaving out directions in which the offsets do not spread (a
straight or planar stretch of line).  The column conditions are imposed per class where its
monopoles form closed lines (sum_a xi_a = 0, which is necessary: summing the row conditions
gives sum_a xi_a = sum_c x_c sum_a W_ac), or end on fixed (pinned) monopoles, whose nodes never
move and take up the flux.  :func:`consistent_values` corrects the values N the same way to
reproduce linear fields (positions exact under affine motions), except in rows where that
would take extrapolating weights (a monopole far outside the hull of its nodes, at a sharp
corner); the corrected N_c(x) is a smooth field (its multipliers depend smoothly on x) and W is
built from its exact derivative along the line before the closure, so that positions and line
elements are pushed forward by one map.  All this is our choice, not Deffo, Ariza & Ortiz's
(JMPS 122 (2019) 566, who impose the weak divergence constraint in the minimisation); it makes
the discrete push-forward keep closed lines closed as the continuous one does (docs/theory.md
§1.6), to round-off (1e-15 on planar lines, ~1e-12 on strongly non-planar ones, where the
first-moment conditions are ill-conditioned).

Junctions (:func:`junction_groups`, :func:`junction_column_blocks`): where lines of several
multiplicities meet at nodes (a dislocation junction b3 = b1 + b2), the lines of one
multiplicity are open, sum xi != 0 per class, and the per-class columns are inconsistent with
the rows.  What the push-forward must keep is the content itself, and R_c = sum_a b_a W_ac = 0
is the condition (docs/theory.md §6.4): so the multiplicities joined by the node rule form one
class of the stencil (a *junction group*), whose columns are closed on sum_a b_a W_ac, one
condition per direction of the span of its multiplicities, where the group's tensor content
sum_a b_a (x) xi_a vanishes (the consistency condition with the rows).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

__all__ = [
    "closure_correction",
    "consistent_values",
    "group_classes",
    "junction_closed",
    "junction_column_blocks",
    "junction_groups",
    "least_change",
    "row_sums",
]


def row_sums(rows: np.ndarray, values: np.ndarray, m: int) -> np.ndarray:
    """sum_k values_k over the entries k of each of the ``m`` rows (``rows``: each entry's
    row), any trailing shape: np.add.at's sums, in the same order (ascending k, so bit for
    bit), as one sparse product instead of its slow element loop.

    >>> row_sums(np.array([1, 1, 0]), np.array([1.0, 2.0, 4.0]), 3).tolist()
    [4.0, 3.0, 0.0]
    >>> row_sums(np.zeros(0, np.int64), np.zeros((0, 3, 3)), 2).shape  # no entries at all
    (2, 3, 3)
    """
    nnz = rows.shape[0]
    if nnz == 0:
        return np.zeros((m, *values.shape[1:]))
    P = sp.csr_matrix((np.ones(nnz), (rows, np.arange(nnz))), shape=(m, nnz))
    return np.asarray(P @ values.reshape(nnz, -1)).reshape((m, *values.shape[1:]))


def _row_local(m: int, blocks: int, total: int) -> np.ndarray:
    """``local`` of :func:`least_change` for a system whose first ``blocks`` blocks of ``m``
    conditions are each on one stencil row (row a in place a of every block) and whose other
    conditions (to ``total``) are not."""
    return np.concatenate([np.tile(np.arange(m), blocks), np.full(total - blocks * m, -1)])


def closure_correction(W0, omega, rows, cols, dl, xi_l, ccls, closed, m, n, sl=None, order=1,
             fixed_rows=None, fixed_cols=None, loose_rows=None, b=None, mixed=None):
    """Least-change correction: rows first-order consistent, closed classes' columns sum to 0.

    ``dl`` are the offsets and ``xi_l`` the line elements in units of the length scale.  Where
    a class mixes multiplicities (``mixed``, per class; ``b`` the multiplicity of every row: a
    junction group, :func:`junction_column_blocks`) its columns are closed on the conserved
    current itself, sum_a b_a W_ac = 0.  Returns the corrected weights and the largest
    constraint violation.
    """
    nnz = W0.shape[0]
    k = np.arange(nnz)
    blocks = [sp.csr_matrix((np.ones(nnz), (rows, k)), shape=(m, nnz))]
    # first moments in each row's principal frame of the offsets; directions in which the
    # offsets do not spread (a straight or planar stretch of line) carry no condition (the
    # line element has no component there either) and would only add round-off
    S = row_sums(rows, omega[:, None, None] * dl[:, :, None] * dl[:, None, :], m)
    ev, E = np.linalg.eigh(S)
    live = ev > 1e-10 * np.maximum(ev[:, 2:3], 1e-300)
    dp = np.einsum("ki,kij->kj", dl, E[rows])
    xp = np.einsum("ai,aij->aj", xi_l, E)
    if fixed_rows is not None:  # no conditions on rows that are held at zero
        live &= ~fixed_rows[:, None]
        blocks[0] = sp.csr_matrix((np.where(fixed_rows[rows], 0.0, 1.0), (rows, k)),
                                  shape=(m, nnz))
    if loose_rows is not None:  # only the zero sums in these rows (a map held at pins)
        live &= ~loose_rows[:, None]
    colmask = closed[ccls[cols]]
    if fixed_cols is not None:
        colmask &= ~fixed_cols[cols]
    rhs = [np.zeros(m)]
    for j in range(3):
        blocks.append(sp.csr_matrix((np.where(live[rows, j], dp[:, j], 0.0), (rows, k)),
                                    shape=(m, nnz)))
        rhs.append(np.where(live[:, j], xp[:, j], 0.0))
    for p in range(2, order + 1):  # d/ds of s^p vanishes at s = 0
        blocks.append(sp.csr_matrix((sl**p, (rows, k)), shape=(m, nnz)))
        rhs.append(np.zeros(m))
    ncol = 0
    if mixed is not None and np.any(mixed):
        vec = mixed[ccls[cols]] & colmask
        colmask = colmask & ~vec
        if np.any(vec):
            extra = junction_column_blocks(b[rows], cols, ccls, vec, n)
            blocks.extend(extra)
            rhs.extend(np.zeros(q.shape[0]) for q in extra)
            ncol += len(extra)
    if np.any(colmask):
        blocks.append(sp.csr_matrix((np.ones(int(colmask.sum())), (cols[colmask], k[colmask])),
                                    shape=(n, nnz)))
        rhs.append(np.zeros(n))
        ncol += 1
    C = sp.vstack(blocks).tocsr()
    r = np.concatenate(rhs)
    # the conditions of the first len(blocks) - ncol blocks are each on one row's entries
    W, best = least_change(C, r, W0, omega, local=_row_local(m, len(blocks) - ncol, C.shape[0]))
    # The column sums alone decide the conservation of the Burgers content (sum_a b_a (x) xi_a
    # changes by sum_c R_c (x) u_c); where the full system is nearly singular (weakly linked
    # pieces of a stencil, rows that leave out a direction in which their offsets hardly
    # spread) the refinement above can stall short of round-off.  So a second least-change
    # step restores the zero-sum conditions (rows, and the columns of closed classes) alone,
    # which are always consistent, to round-off.
    zero = [blocks[0]] + (blocks[len(blocks) - ncol:] if ncol else [])
    Cz = sp.vstack(zero).tocsr()
    W, _ = least_change(Cz, np.zeros(Cz.shape[0]), W, omega, polish=True,
                        local=_row_local(m, 1, Cz.shape[0]))
    best = float(np.abs(r - C @ W).max())
    return W, best


def junction_groups(b: np.ndarray, rtol: float = 1e-9) -> np.ndarray:
    """Labels of the junction groups of the monopoles: multiplicities are joined where one of
    them is a signed sum of two others present, b_k = +-b_i +-b_j (the flux through a junction
    node: Frank's rule, sum b = 0 at every node of a network of lines, F. C. Frank, Phil. Mag.
    42 (1951) 809); every other multiplicity is a group of its own.  A pure function of the
    multiplicities present, so that the groups need no line connectivity either.

    >>> s = 3 ** -0.5
    >>> b = np.array([[s, s, s], [s, -s, -s], [2 * s, 0, 0], [0, 0, 1.0]])
    >>> g = junction_groups(b)      # 1/2[111] + 1/2[1-1-1] = [100], and [001] alone
    >>> bool(g[0] == g[1] == g[2] != g[3])
    True
    """
    b = np.asarray(b, dtype=np.float64)
    if b.shape[0] == 0:
        return np.zeros(0, dtype=np.int64)
    uniq, ids = np.unique(b, axis=0, return_inverse=True)
    ids = ids.reshape(-1)
    k = uniq.shape[0]
    parent = np.arange(k)

    def root(i):
        while parent[i] != i:
            i = parent[i]
        return i

    if k >= 3:
        scale = rtol * float(np.linalg.norm(uniq, axis=1).max())
        i, j = np.triu_indices(k, 1)
        for si in (1.0, -1.0):
            for sj in (1.0, -1.0):
                combo = si * uniq[i] + sj * uniq[j]
                hit = np.linalg.norm(combo[:, None, :] - uniq[None, :, :], axis=2) <= scale
                for p, q in zip(*np.nonzero(hit), strict=True):
                    for r in (i[p], j[p]):
                        parent[root(r)] = root(q)
    roots = np.array([root(a) for a in range(k)])
    _, lab = np.unique(roots, return_inverse=True)
    return lab.reshape(-1)[ids].astype(np.int64)


def group_classes(cls: np.ndarray, groups: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The classes of a stencil built on junction groups: one per group label, and whether
    each mixes multiplicities (``cls``: one id per multiplicity)."""
    _, gcls = np.unique(np.asarray(groups), return_inverse=True)
    gcls = gcls.reshape(-1).astype(np.int64)
    ng = int(gcls.max()) + 1
    pairs = np.unique(np.stack([gcls, np.asarray(cls, np.int64)], axis=1), axis=0)
    mixed = np.bincount(pairs[:, 0], minlength=ng) > 1
    return gcls, mixed


def junction_closed(closed, mixed, gcls, b, xi, fixed) -> np.ndarray:
    """``closed`` with the groups that mix multiplicities closed where their tensor content
    vanishes, |sum_a b_a (x) xi_a| <= 1e-10 sum_a |b_a| |xi_a| (the condition under which
    :func:`junction_column_blocks` and the rows' first moments are consistent), or where they
    end on fixed monopoles, whose nodes take up the flux."""
    closed = closed.copy()
    for g in np.flatnonzero(mixed):
        sel = gcls == g
        content = b[sel].T @ xi[sel]
        size = float(np.sum(np.linalg.norm(b[sel], axis=1) * np.linalg.norm(xi[sel], axis=1)))
        closed[g] = bool(np.linalg.norm(content) <= 1e-10 * size or np.any(fixed[sel]))
    return closed


def junction_column_blocks(brows, cols, ccls, sel, n) -> list:
    """The column conditions of classes that mix multiplicities (junction groups), on the
    conserved current itself: R_c = sum_a b_a W_ac = 0 for every column c of such a class
    (docs/theory.md §6.4, eq. 6.4: the content changes by sum_c R_c (x) u_c, so R_c = 0 is what
    keeps it, with one multiplicity per class the plain column sum times b).  One block per
    direction of an orthonormal basis of the span of the class's multiplicities (a BCC junction
    1/2[111] + 1/2[1-1-1] = [100] spans a plane: two conditions per column, not three, since
    R_c has no component normal to that plane), entries b_a . e_j on the pattern ``sel``.

    These conditions and the rows' first moments are consistent only where the class's tensor
    content vanishes, sum_a b_a (x) xi_a = 0 (summing the rows' conditions weighted by b_a; for
    a network of lines, Frank's rule sum b = 0 at every junction node: F. C. Frank, Phil. Mag.
    42 (1951) 809), which is what ``closed`` says of such a class.
    """
    nnz = cols.shape[0]
    k = np.arange(nnz)
    out = []
    classes = np.unique(ccls[cols[sel]])
    # the span of each class's multiplicities, from the SVD of the distinct ones
    basis = {}
    dim = 0
    for g in classes:
        bg = np.unique(brows[sel & (ccls[cols] == g)], axis=0)
        _, sv, vt = np.linalg.svd(bg, full_matrices=False)
        r = int(np.sum(sv > 1e-12 * max(float(sv[0]), 1e-300)))
        basis[int(g)] = vt[:r]
        dim = max(dim, r)
    for j in range(dim):
        e = np.zeros((nnz, 3))
        live = np.zeros(nnz, bool)
        for g, vt in basis.items():
            if j < vt.shape[0]:
                on = sel & (ccls[cols] == g)
                e[on] = vt[j]
                live |= on
        val = np.einsum("ki,ki->k", brows, e)
        out.append(sp.csr_matrix((val[live], (cols[live], k[live])), shape=(n, nnz)))
    return out


# Above this many non-zeros of C D C^T the rows' own conditions are eliminated first
# (:class:`_SchurSolve`); below, one LU is as fast.  The two solve a singular, regularised
# system and agree to its conditioning (~1e-10 of W), not bit for bit, and the line-based
# emission example's trajectory is that sensitive: with the Schur solve on its stencils
# (at most 1.2e5 non-zeros) its pinch-offs moved from t = 2532, 5888 to 2548, 5956, and at
# t = 6896 its emitted loop was no longer recovered as a cycle (docs/dislocations.md
# "Session 21").  An emitted line-free loop at a support of 6 a has 8.7e5 and 2.6e6.
SCHUR_FROM = 300_000


class _SchurSolve:
    """Solves A z = v for a symmetric positive definite A whose leading constraints are
    local to the rows of a stencil (``local``: that row for each of them, -1 for the others;
    each row's constraints couple in A only with one another, a block of q x q): the blocks
    are inverted at once and the rest is the Schur complement S = A_cc - A_cr A_rr^-1 A_rc,
    one unknown per remaining constraint (a column of the stencil), factorised with a
    symmetric fill-reducing ordering.  The same solution as a factorisation of all of A, with
    a fraction of its fill: on an emitted Frank-Read loop's stencil (2 921 rows, 452 970
    entries, q = 4) 1.1 s instead of 4.0 s for the first system and 0.4 s instead of 1.4 s
    for the zero-sum one (AMD EPYC Zen 5, beside another run)."""

    def __init__(self, A: sp.csr_matrix, local: np.ndarray):
        rloc = np.flatnonzero(local >= 0)
        order = rloc[np.argsort(local[rloc], kind="stable")]
        m = np.unique(local[rloc]).size
        q = order.size // m
        self.r_idx = order  # (m q): row blocks, each q consecutive
        self.c_idx = np.flatnonzero(local < 0)
        Ar = A[order]
        Arr = Ar[:, order].tocsr()
        pos = np.arange(order.size).reshape(m, q)
        B = np.zeros((m, q, q))
        for i in range(q):
            for j in range(q):
                B[:, i, j] = np.asarray(Arr[pos[:, i], pos[:, j]]).ravel()
        inv = np.linalg.inv(B)
        ii = np.repeat(pos, q, axis=1).ravel()
        jj = np.tile(pos, (1, q)).ravel()
        self.Ainv = sp.csr_matrix((inv.ravel(), (ii, jj)), shape=(order.size, order.size))
        self.S = None
        if self.c_idx.size:
            self.Arc = Ar[:, self.c_idx].tocsr()
            Acc = A[self.c_idx][:, self.c_idx]
            S = (Acc - self.Arc.T @ (self.Ainv @ self.Arc)).tocsc()
            self.S = spla.splu(S, permc_spec="MMD_AT_PLUS_A")

    def solve(self, v: np.ndarray) -> np.ndarray:
        vr, z = v[self.r_idx], np.empty_like(v)
        if self.S is None:
            z[self.r_idx] = self.Ainv @ vr
            return z
        y = self.S.solve(v[self.c_idx] - self.Arc.T @ (self.Ainv @ vr))
        z[self.r_idx] = self.Ainv @ (vr - self.Arc @ y)
        z[self.c_idx] = y
        return z


def least_change(C, r, W0, omega, polish=False, local=None):
    """W = W0 + omega C^T z, the least change of W0 in the norm sum dW_k^2 / omega_k that
    satisfies C W = r (a consistent, possibly singular system), and the largest violation.
    ``polish``: where the refinement stalls above round-off on a system known to be
    consistent, finish with LSQR on (C D) y = r - C W, D = diag(sqrt omega), whose minimum-norm
    solution is the least change (Paige & Saunders, ACM TOMS 8 (1982) 43).  ``local``: per
    condition, the stencil row it belongs to where it involves the entries of that row alone
    (-1 for the others), the same number for every row; the system is then solved by
    eliminating those first (:class:`_SchurSolve`)."""
    res0 = r - C @ W0
    K = (C @ sp.diags(omega) @ C.T).tocsc()
    # Jacobi-equilibrated, slightly regularised factorisation, then iterative refinement: the
    # system is singular (four null directions per closed class) but consistent, and only
    # omega C^T z matters
    dg = K.diagonal()
    # (the floor keeps an all-zero K, every node pinned, finite: its z is zero)
    S = sp.diags(1.0 / np.sqrt(dg + max(1e-30 * float(dg.max()), np.finfo(float).tiny)))
    A = S @ K @ S + sp.identity(K.shape[0]) * 1e-12
    schur = local is not None and np.any(np.asarray(local) >= 0) and K.nnz > SCHUR_FROM
    lu = _SchurSolve(A.tocsr(), np.asarray(local)) if schur else spla.splu(A.tocsc())
    z = np.zeros(K.shape[0])
    W, best = W0, float(np.abs(res0).max())
    scale = max(float(np.abs(r).max()), 1.0)
    for _ in range(40):
        if best <= 1e-15 * scale:
            break
        z_try = z + S @ lu.solve(S @ (res0 - K @ z))
        W_try = W0 + omega * (C.T @ z_try)
        res = float(np.abs(r - C @ W_try).max())
        if res >= best:
            break
        z, W, best = z_try, W_try, res
    if polish and best > 1e-14 * scale:
        # measured on the column sums of an emitted Frank-Read loop's stencil (18 386
        # entries): the refinement stalled at 8e-8, LSQR reached 2e-15 in 0.4 s
        d = np.sqrt(omega)
        y = spla.lsqr(C @ sp.diags(d), r - C @ W, atol=1e-16, btol=1e-16,
                      iter_lim=20 * C.shape[0])[0]
        W_try = W + d * y
        res = float(np.abs(r - C @ W_try).max())
        if res < best:
            W, best = W_try, res
    return W, best


def consistent_values(N, dN, rows, dl, tl, m, sl=None, order=1):
    """The corrected shape functions and their derivative along the line, at every row.

    N_k (1 + alpha_a + beta_a . q_k) is the least change (in the N-weighted norm) that makes
    every row reproduce constants and linear fields exactly, sum N = 1, sum N d = 0 (and
    sum N s^p = 0 for 2 <= p <= order along the tangent).  The multipliers depend smoothly on
    the evaluation point, so the corrected N_c(x) is a smooth field; its derivative along the
    row's tangent (``dN`` is that of the plain field, ``tl`` the row tangents, ``dl`` and
    ``sl`` the offsets in units of the length scale, derivatives per unit of it) is returned
    with it, so that positions and line elements are pushed forward by one and the same map.
    """
    cols_q = [np.ones((dl.shape[0], 1)), dl] + [sl[:, None] ** p for p in range(2, order + 1)]
    q = np.concatenate(cols_q, axis=1)
    # d q / d s when the evaluation point moves along its tangent: the offsets d = x_c - x
    # change by -t, s by -1
    dq = np.concatenate([np.zeros((dl.shape[0], 1)), -tl[rows]]
                        + [-p * sl[:, None] ** (p - 1) for p in range(2, order + 1)], axis=1)
    A = row_sums(rows, N[:, None, None] * q[:, :, None] * q[:, None, :], m)
    qdq = dq[:, :, None] * q[:, None, :]
    dA = row_sums(rows, dN[:, None, None] * q[:, :, None] * q[:, None, :]
                  + N[:, None, None] * (qdq + qdq.transpose(0, 2, 1)), m)
    r = row_sums(rows, N[:, None] * q, m)
    dr = row_sums(rows, dN[:, None] * q + N[:, None] * dq, m)
    rhs = -r
    rhs[:, 0] += 1.0
    Ainv = np.linalg.pinv(A, rcond=1e-10)
    sol = np.einsum("aij,aj->ai", Ainv, rhs)
    dsol = np.einsum("aij,aj->ai", Ainv, -dr - np.einsum("aij,aj->ai", dA, sol))
    f = 1.0 + np.einsum("ki,ki->k", sol[rows], q)
    out = N * f
    dout = dN * f + N * (np.einsum("ki,ki->k", dsol[rows], q)
                         + np.einsum("ki,ki->k", sol[rows], dq))
    # where the monopole lies far outside the hull of its nodes (a sharp corner), exactness
    # takes extrapolating weights: keep the plain (positive) weights in such rows
    lo = np.full(m, np.inf)
    hi = np.full(m, -np.inf)
    np.minimum.at(lo, rows, out)
    np.maximum.at(hi, rows, out)
    wild = (lo < -0.2) | (hi > 1.2)
    return np.where(wild[rows], N, out), np.where(wild[rows], dN, dout)

