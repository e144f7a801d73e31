"""The transport map and the push-forward of 0-, 1- and 2-currents (docs/theory.md §1, §2.1).

The incremental map is interpolated from nodal displacements u_a with the shape functions of the
*old* configuration:

    φ(x_p) = x_p + Σ_a N_a(x_p) u_a,      ΔF_p = ∇φ(x_p) = I + Σ_a u_a ⊗ ∇N_a(x_p)

(Li, Habbal & Ortiz, IJNME 83 (2010) 1541, eqs. (37)–(40)). Writing the map with displacements
rather than with the new positions Σ x_{a,k+1} N_a keeps round-off small; both are identical by the
consistency of the shape functions. What a particle carries is then updated exactly:

| current          | carries                 | push-forward                    |
|------------------|-------------------------|---------------------------------|
| 0 (mass)         | m, V, F                 | m fixed, V ← det ΔF V, F ← ΔF F |
| 1 (line)         | b, ξ                    | b fixed, ξ ← ΔF ξ               |
| 2 (surface)      | vector area A           | A ← det(ΔF) ΔF⁻ᵀ A (cofactor)   |

Every solver uses these functions; none re-implements them. The scatter (transpose) products
accumulate into a fixed number of chunks, so sums do not depend on the thread count.

Example:
    >>> import numpy as np
    >>> from monge.core.shape import shape_functions
    >>> nodes = np.linspace(0.0, 1.0, 21)[:, None]
    >>> sf = shape_functions(np.array([[0.4], [0.6]]), nodes, h=0.05)
    >>> dF = deformation_gradient(sf, 0.1 * nodes)          # uniform stretch by 1.1
    >>> bool(np.allclose(dF[:, 0, 0], 1.1))
    True
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager

import numba as nb
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

from monge.core.shape import ShapeFunctions

SCATTER_CHUNKS = 8


@intrinsic
def _fma(typingctx, a, b, c):
    """a·b + c rounded once (llvm.fma: the hardware FMA on every x86-64 CPU since 2013)."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        d = ir.DoubleType()
        fn = builder.module.declare_intrinsic("llvm.fma", [d], ir.FunctionType(d, [d, d, d]))
        return builder.call(fn, args)

    return sig, codegen


# The sums of _interpolate and _gradient are written as explicit fused multiply-adds in row
# order, without fastmath. The former fastmath builds computed exactly this (measured bitwise
# on random CSR arrays, k, d = 1..3, and on the examples: benchmarks/compare_revisions.py), but
# what fastmath computes is the optimiser's choice, and numba's cached build of a fastmath
# parallel kernel was optimised differently from the build compiled in the process (a Sod
# run's energy 1.3752843456958814 fresh, ...8999 from the cache), so they were compiled in
# every process (about 1.3 s each at start-up). Without fast-math flags LLVM may neither
# reorder nor re-fuse these sums: every build rounds the same, so they are cached.
@nb.njit(parallel=True, cache=True)
def _interpolate(indptr, indices, values, nodal, out):
    P = indptr.shape[0] - 1
    k = nodal.shape[1]
    for p in nb.prange(P):
        for c in range(k):
            out[p, c] = 0.0
        for j in range(indptr[p], indptr[p + 1]):
            a = indices[j]
            for c in range(k):
                out[p, c] = _fma(values[j], nodal[a, c], out[p, c])


# k ≤ 3 (positions, velocities, scalars: most calls) with the sums in registers. _interpolate's
# chain through out[p, c] goes to memory and back at every entry (numba cannot rule out that
# out aliases nodal): 2.7× slower at k = 3. The same FMAs in the same order: the same bits. Its
# own kernel: the branches inside _interpolate made LLVM compile its general loop 2-3× slower.
@nb.njit(parallel=True, cache=True)
def _interpolate_small(indptr, indices, values, nodal, out):
    P = indptr.shape[0] - 1
    k = nodal.shape[1]
    if k == 1:
        for p in nb.prange(P):
            a0 = 0.0
            for j in range(indptr[p], indptr[p + 1]):
                a0 = _fma(values[j], nodal[indices[j], 0], a0)
            out[p, 0] = a0
    elif k == 2:
        for p in nb.prange(P):
            a0 = a1 = 0.0
            for j in range(indptr[p], indptr[p + 1]):
                a = indices[j]
                v = values[j]
                a0 = _fma(v, nodal[a, 0], a0)
                a1 = _fma(v, nodal[a, 1], a1)
            out[p, 0] = a0
            out[p, 1] = a1
    else:
        for p in nb.prange(P):
            a0 = a1 = a2 = 0.0
            for j in range(indptr[p], indptr[p + 1]):
                a = indices[j]
                v = values[j]
                a0 = _fma(v, nodal[a, 0], a0)
                a1 = _fma(v, nodal[a, 1], a1)
                a2 = _fma(v, nodal[a, 2], a2)
            out[p, 0] = a0
            out[p, 1] = a1
            out[p, 2] = a2


# Not cached: numba's cached build of this fastmath parallel kernel rounds differently from the
# build it compiles in the process (see above), so a run in a fresh folder, a second process or
# a restart would not repeat its numbers; compiled in every process it always does. Unlike
# _interpolate and _gradient its fastmath build does not compute plain row-order FMAs (it
# differs from them by ~1e-15 relative on long rows: LLVM reassociates the nine sums), so
# replacing it would change the 3D results in their last bits; only 3D runs compile it.
@nb.njit(parallel=True, cache=False, fastmath=True)
def _gradient33(indptr, indices, grads, nodal, out):
    """:func:`_gradient` for 3 components in 3D, with the 9 sums in registers."""
    for p in nb.prange(indptr.shape[0] - 1):
        a00 = a01 = a02 = a10 = a11 = a12 = a20 = a21 = a22 = 0.0
        for j in range(indptr[p], indptr[p + 1]):
            a = indices[j]
            f0 = nodal[a, 0]
            f1 = nodal[a, 1]
            f2 = nodal[a, 2]
            g0 = grads[j, 0]
            g1 = grads[j, 1]
            g2 = grads[j, 2]
            a00 += f0 * g0
            a01 += f0 * g1
            a02 += f0 * g2
            a10 += f1 * g0
            a11 += f1 * g1
            a12 += f1 * g2
            a20 += f2 * g0
            a21 += f2 * g1
            a22 += f2 * g2
        out[p, 0, 0] = a00
        out[p, 0, 1] = a01
        out[p, 0, 2] = a02
        out[p, 1, 0] = a10
        out[p, 1, 1] = a11
        out[p, 1, 2] = a12
        out[p, 2, 0] = a20
        out[p, 2, 1] = a21
        out[p, 2, 2] = a22


@nb.njit(parallel=True, cache=True)  # row-order FMAs, cached: see _interpolate
def _gradient(indptr, indices, grads, nodal, out):
    P = indptr.shape[0] - 1
    k = nodal.shape[1]
    d = grads.shape[1]
    for p in nb.prange(P):
        for c in range(k):
            for q in range(d):
                out[p, c, q] = 0.0
        for j in range(indptr[p], indptr[p + 1]):
            a = indices[j]
            for c in range(k):
                for q in range(d):
                    out[p, c, q] = _fma(nodal[a, c], grads[j, q], out[p, c, q])


@nb.njit(parallel=True, cache=True)  # row-order FMAs, cached: see _interpolate
def _gradient_small(indptr, indices, grads, nodal, out):
    """:func:`_gradient` for k ≤ 2 components in d ≤ 2 (the 2D and 1D velocity gradients)
    with the sums in registers: the same FMAs in the same order, the same bits."""
    P = indptr.shape[0] - 1
    k = nodal.shape[1]
    d = grads.shape[1]
    for p in nb.prange(P):
        a00 = a01 = a10 = a11 = 0.0
        for j in range(indptr[p], indptr[p + 1]):
            a = indices[j]
            f0 = nodal[a, 0]
            f1 = nodal[a, 1] if k > 1 else 0.0
            g0 = grads[j, 0]
            g1 = grads[j, 1] if d > 1 else 0.0
            a00 = _fma(f0, g0, a00)
            a01 = _fma(f0, g1, a01)
            a10 = _fma(f1, g0, a10)
            a11 = _fma(f1, g1, a11)
        out[p, 0, 0] = a00
        if d > 1:
            out[p, 0, 1] = a01
        if k > 1:
            out[p, 1, 0] = a10
            if d > 1:
                out[p, 1, 1] = a11


@nb.njit(parallel=True, cache=True)
def _chunk_total(part, nchunks, n_nodes, k):  # pragma: no cover - compiled
    """The scatters' per-chunk sums added in chunk order (the same bits on any thread count)."""
    out = np.empty((n_nodes, k))
    for a in nb.prange(n_nodes):
        for c in range(k):
            acc = part[0, a, c]
            for ch in range(1, nchunks):
                acc += part[ch, a, c]
            out[a, c] = acc
    return out


@nb.njit(parallel=True, cache=True)
def _scatter(indptr, indices, values, weights, mask, part):
    """out[a, c] = Σ_p values[p, a] weights[p, c] at the nodes with mask[a] (zero elsewhere):
    per chunk into the scratch ``part`` (nchunks, n_nodes, k), then summed in chunk order,
    part[0] + part[1] + … — the order of _reduce's part.sum(axis=0), bit for bit — without
    a fresh zeroed (nchunks, n_nodes, k) array and a second pass in numpy at every call."""
    P = indptr.shape[0] - 1
    nchunks, n_nodes, k = part.shape
    size = (P + nchunks - 1) // nchunks
    for ch in nb.prange(nchunks):
        part[ch] = 0.0
        for p in range(ch * size, min((ch + 1) * size, P)):
            for j in range(indptr[p], indptr[p + 1]):
                a = indices[j]
                if mask[a]:
                    for c in range(k):
                        part[ch, a, c] += values[j] * weights[p, c]
    return _chunk_total(part, nchunks, n_nodes, k)


@nb.njit(parallel=True, cache=True)
def _scatter_small(indptr, indices, values, weights, mask, part):
    """:func:`_scatter` for k ≤ 3, a point's weights read once and not once per entry (2× at
    k = 1 and 3); the same products and sums in the same order: the same bits."""
    P = indptr.shape[0] - 1
    nchunks, n_nodes, k = part.shape
    size = (P + nchunks - 1) // nchunks
    for ch in nb.prange(nchunks):
        part[ch] = 0.0
        pc = part[ch]
        for p in range(ch * size, min((ch + 1) * size, P)):
            w0 = weights[p, 0]
            w1 = weights[p, 1] if k > 1 else 0.0
            w2 = weights[p, 2] if k > 2 else 0.0
            if k == 1:
                for j in range(indptr[p], indptr[p + 1]):
                    a = indices[j]
                    if mask[a]:
                        pc[a, 0] += values[j] * w0
            elif k == 2:
                for j in range(indptr[p], indptr[p + 1]):
                    a = indices[j]
                    if mask[a]:
                        v = values[j]
                        pc[a, 0] += v * w0
                        pc[a, 1] += v * w1
            else:
                for j in range(indptr[p], indptr[p + 1]):
                    a = indices[j]
                    if mask[a]:
                        v = values[j]
                        pc[a, 0] += v * w0
                        pc[a, 1] += v * w1
                        pc[a, 2] += v * w2
    return _chunk_total(part, nchunks, n_nodes, k)


# The scratch of the per-chunk sums of _scatter and _scatter_stress, kept across calls (it only
# grows; one per process: nothing in monge calls the scatters from concurrent Python threads),
# and the all-true node mask of the last scatter without one.
_scratch = np.empty(0)
_all_nodes = np.ones(0, dtype=np.bool_)


def _scatter_part(n_nodes: int, k: int) -> np.ndarray:
    global _scratch
    size = SCATTER_CHUNKS * n_nodes * k
    if _scratch.shape[0] < size:
        _scratch = np.empty(size)
    return _scratch[:size].reshape(SCATTER_CHUNKS, n_nodes, k)


@nb.njit(parallel=True, cache=True)
def _scatter_grad(indptr, indices, grads, weights, n_nodes, nchunks):
    """out[a, q] = Σ_p weights[p] ∇_q N_a(x_p)  (weights a scalar per point)."""
    P = indptr.shape[0] - 1
    d = grads.shape[1]
    part = np.zeros((nchunks, n_nodes, d))
    size = (P + nchunks - 1) // nchunks
    for ch in nb.prange(nchunks):
        for p in range(ch * size, min((ch + 1) * size, P)):
            w = weights[p]
            for j in range(indptr[p], indptr[p + 1]):
                a = indices[j]
                for q in range(d):
                    part[ch, a, q] += w * grads[j, q]
    return part  # per-chunk partial sums; reduced in a fixed order by _reduce


@nb.njit(parallel=True, cache=True)
def _scatter_stress(indptr, indices, grads, stress, part):
    """out[a, i] = Σ_p Σ_j stress[p, i, j] ∇_j N_a(x_p): the internal-force assembly, per chunk
    into the scratch ``part`` (nchunks, n_nodes, d) and summed in chunk order (as _scatter)."""
    P = indptr.shape[0] - 1
    nchunks, n_nodes, d = part.shape
    size = (P + nchunks - 1) // nchunks
    for ch in nb.prange(nchunks):
        part[ch] = 0.0
        pc = part[ch]
        for p in range(ch * size, min((ch + 1) * size, P)):
            if d == 3:
                # The point's stress in registers, read once (2× faster); the sums are the
                # general loop's, in its order (from 0.0, q = 0, 1, 2): the same bits.
                s00, s01, s02 = stress[p, 0, 0], stress[p, 0, 1], stress[p, 0, 2]
                s10, s11, s12 = stress[p, 1, 0], stress[p, 1, 1], stress[p, 1, 2]
                s20, s21, s22 = stress[p, 2, 0], stress[p, 2, 1], stress[p, 2, 2]
                for j in range(indptr[p], indptr[p + 1]):
                    a = indices[j]
                    g0, g1, g2 = grads[j, 0], grads[j, 1], grads[j, 2]
                    pc[a, 0] += ((0.0 + s00 * g0) + s01 * g1) + s02 * g2
                    pc[a, 1] += ((0.0 + s10 * g0) + s11 * g1) + s12 * g2
                    pc[a, 2] += ((0.0 + s20 * g0) + s21 * g1) + s22 * g2
            elif d == 2:
                s00, s01 = stress[p, 0, 0], stress[p, 0, 1]
                s10, s11 = stress[p, 1, 0], stress[p, 1, 1]
                for j in range(indptr[p], indptr[p + 1]):
                    a = indices[j]
                    g0, g1 = grads[j, 0], grads[j, 1]
                    pc[a, 0] += (0.0 + s00 * g0) + s01 * g1
                    pc[a, 1] += (0.0 + s10 * g0) + s11 * g1
            else:
                for j in range(indptr[p], indptr[p + 1]):
                    a = indices[j]
                    for i in range(d):
                        acc = 0.0
                        for q in range(d):
                            acc += stress[p, i, q] * grads[j, q]
                        pc[a, i] += acc
    return _chunk_total(part, nchunks, n_nodes, d)


@nb.njit(cache=True)
def moments_chunk(part, ch, lo, hi, indptr, indices, values, grads, w, V):
    """Chunk ``ch`` of :func:`_moments`: the points lo ≤ p < hi added into part[ch] (also the
    serial fused step of monge.solvers.mass_transport.fused, which keeps this order)."""
    d = grads.shape[1]
    for p in range(lo, hi):
        wp = w[p]
        vp = V[p]
        for j in range(indptr[p], indptr[p + 1]):
            a = indices[j]
            part[ch, a, 0] += wp * values[j]
            part[ch, a, 1] += vp * values[j]
            for q in range(d):
                part[ch, a, 2 + q] += wp * grads[j, q]
                part[ch, a, 2 + d + q] += vp * grads[j, q]


@nb.njit(parallel=True, cache=True)
def _moments(indptr, indices, values, grads, w, V, n_nodes, nchunks):
    """One pass for Σ_p w_p N_a, Σ_p V_p N_a, Σ_p w_p ∇N_a and Σ_p V_p ∇N_a."""
    P = indptr.shape[0] - 1
    d = grads.shape[1]
    part = np.zeros((nchunks, n_nodes, 2 + 2 * d))
    size = (P + nchunks - 1) // nchunks
    for ch in nb.prange(nchunks):
        moments_chunk(part, ch, ch * size, min((ch + 1) * size, P), indptr, indices, values,
                      grads, w, V)
    return part  # per-chunk partial sums; reduced in a fixed order by _reduce


@nb.njit(parallel=True, cache=True)
def _moments3(indptr, indices, values, grads, w, V, n_nodes, nchunks):
    """:func:`_moments` in 3D with the loop over the gradient's components unrolled and the
    row's entries read once: the same sums in the same order, the same bits."""
    P = indptr.shape[0] - 1
    part = np.zeros((nchunks, n_nodes, 8))
    size = (P + nchunks - 1) // nchunks
    for ch in nb.prange(nchunks):
        pc = part[ch]
        for p in range(ch * size, min((ch + 1) * size, P)):
            wp = w[p]
            vp = V[p]
            for j in range(indptr[p], indptr[p + 1]):
                a = indices[j]
                v = values[j]
                g0, g1, g2 = grads[j, 0], grads[j, 1], grads[j, 2]
                pc[a, 0] += wp * v
                pc[a, 1] += vp * v
                pc[a, 2] += wp * g0
                pc[a, 5] += vp * g0
                pc[a, 3] += wp * g1
                pc[a, 6] += vp * g1
                pc[a, 4] += wp * g2
                pc[a, 7] += vp * g2
    return part


def nodal_moments(sf: ShapeFunctions, weights: np.ndarray, volumes: np.ndarray):
    """(Σ_p w_p N_a, Σ_p V_p N_a, Σ_p w_p ∇N_a, Σ_p V_p ∇N_a) in one pass over the CSR arrays."""
    d = sf.dim
    kernel = _moments3 if d == 3 else _moments
    out = _reduce(kernel(sf.indptr, sf.indices, sf.values, sf.gradients,
                         np.ascontiguousarray(weights, dtype=np.float64),
                         np.ascontiguousarray(volumes, dtype=np.float64), sf.n_nodes,
                         SCATTER_CHUNKS))
    return out[:, 0], out[:, 1], out[:, 2:2 + d], out[:, 2 + d:]


# The completion of the nodal sums over the processes of a distributed run, or None (serial).
# It is the core's one hook point: every scatter's sum Σ_p (…) N_a or (…) ∇N_a ends in _reduce,
# so the distributed run installs its Sums.complete (monge.core.sums) here for the duration of
# its call of the step (:func:`completing`) instead of every solver threading it through each
# scatter, and the shape functions, built in a dozen places, stay plain arrays.
_completion: Callable[[np.ndarray], np.ndarray] | None = None


@contextmanager
def completing(complete: Callable[[np.ndarray], np.ndarray]) -> Iterator[None]:
    """Within it, every nodal sum of this module (the scatters) is passed through
    ``complete`` (partial sums over this process's points → the totals; a collective call
    under MPI, :meth:`monge.core.sums.Sums.complete`)."""
    global _completion
    saved, _completion = _completion, complete
    try:
        yield
    finally:
        _completion = saved


def _reduce(part: np.ndarray) -> np.ndarray:
    """Sum the per-chunk partial nodal sums (nchunks, n_nodes, k) in chunk order (and complete
    them over the processes inside :func:`completing`)."""
    out = part.sum(axis=0)
    return out if _completion is None else _completion(out)


def _as2d(a: np.ndarray) -> tuple[np.ndarray, bool]:
    a = np.ascontiguousarray(a, dtype=np.float64)
    if a.ndim == 1:
        return a[:, None], True
    return a, False


def interpolate(sf: ShapeFunctions, nodal: np.ndarray) -> np.ndarray:
    """Σ_a N_a(x_p) f_a at every point; ``nodal`` is (n_nodes,) or (n_nodes, k)."""
    f, flat = _as2d(nodal)
    out = np.empty((sf.n_points, f.shape[1]))
    (_interpolate_small if f.shape[1] <= 3 else _interpolate)(sf.indptr, sf.indices, sf.values,
                                                             f, out)
    return out[:, 0] if flat else out


def gradient(sf: ShapeFunctions, nodal: np.ndarray) -> np.ndarray:
    """Σ_a f_a ⊗ ∇N_a(x_p): (P, k, dim) for ``nodal`` (n_nodes, k), (P, dim) for (n_nodes,)."""
    f, flat = _as2d(nodal)
    out = np.empty((sf.n_points, f.shape[1], sf.dim))
    k = f.shape[1]
    if k == 3 and sf.dim == 3:
        kernel = _gradient33
    elif k <= 2 and sf.dim <= 2:
        kernel = _gradient_small
    else:
        kernel = _gradient
    kernel(sf.indptr, sf.indices, sf.gradients, f, out)
    return out[:, 0, :] if flat else out


def scatter(sf: ShapeFunctions, weights: np.ndarray, mask: np.ndarray | None = None
            ) -> np.ndarray:
    """Σ_p N_a(x_p) w_p at every node (the transpose of :func:`interpolate`); with ``mask``
    (bool per node), only at those nodes (zero elsewhere)."""
    w, flat = _as2d(weights)
    global _all_nodes
    n = sf.n_nodes
    if mask is None:
        if _all_nodes.shape[0] != n:
            _all_nodes = np.ones(n, dtype=np.bool_)
        mask = _all_nodes
    else:
        mask = np.ascontiguousarray(mask, dtype=np.bool_)
    kernel = _scatter_small if w.shape[1] <= 3 else _scatter
    out = kernel(sf.indptr, sf.indices, sf.values, w, mask, _scatter_part(n, w.shape[1]))
    if _completion is not None:  # as in _reduce
        out = _completion(out)
    return out[:, 0] if flat else out


def scatter_gradient(sf: ShapeFunctions, weights: np.ndarray) -> np.ndarray:
    """Σ_p w_p ∇N_a(x_p) at every node, (n_nodes, dim), for a scalar weight per point."""
    w = np.ascontiguousarray(weights, dtype=np.float64)
    return _reduce(_scatter_grad(sf.indptr, sf.indices, sf.gradients, w, sf.n_nodes,
                                 SCATTER_CHUNKS))


def scatter_stress(sf: ShapeFunctions, stress_volume: np.ndarray) -> np.ndarray:
    """Σ_p (σ_p V_p) ∇N_a(x_p) at every node, for ``stress_volume`` (P, dim, dim)."""
    s = np.ascontiguousarray(stress_volume, dtype=np.float64)
    out = _scatter_stress(sf.indptr, sf.indices, sf.gradients, s,
                          _scatter_part(sf.n_nodes, sf.dim))
    return out if _completion is None else _completion(out)


def nodal_average(sf: ShapeFunctions, weights: np.ndarray, values: np.ndarray) -> np.ndarray:
    """A point field averaged over the nodes and interpolated back,
    f̄_p = Σ_a N_a(x_p) f_a with f_a = Σ_q N_a(x_q) w_q f_q / Σ_q N_a(x_q) w_q.

    The smoothing of the average-nodal-pressure element (Bonet & Burton, Commun. Numer.
    Meth. Eng. 14 (1998) 437), with the tetrahedron's ¼ replaced by N_a(x_p). With the point
    weights w it is self-adjoint, Σ_p w_p f̄_p g_p = Σ_p w_p f_p ḡ_p, which is what makes a
    pressure averaged this way do exactly the work of the averaged volume change. It keeps a
    uniform field exactly (Σ_a N_a = 1). A point without nodes (an empty row) gets 0.

    >>> import numpy as np
    >>> from monge.core.shape import shape_functions
    >>> nodes = np.linspace(0.0, 1.0, 11)[:, None]
    >>> x = np.linspace(0.05, 0.95, 10)[:, None]
    >>> sf = shape_functions(x, nodes, h=0.1, gamma=4.0)
    >>> w = np.full(10, 0.1)
    >>> bool(np.allclose(nodal_average(sf, w, np.full(10, 2.0)), 2.0))
    True
    >>> f, g = np.sin(7 * x[:, 0]), x[:, 0] ** 2
    >>> bool(np.isclose(w @ (nodal_average(sf, w, f) * g), w @ (f * nodal_average(sf, w, g))))
    True
    """
    w = np.ascontiguousarray(weights, dtype=np.float64)
    f = np.ascontiguousarray(values, dtype=np.float64)
    both = scatter(sf, np.stack([w * f, w], axis=1))
    fa = np.divide(both[:, 0], both[:, 1], out=np.zeros(both.shape[0]), where=both[:, 1] > 0)
    return interpolate(sf, fa)


def map_points(sf: ShapeFunctions, points: np.ndarray, u: np.ndarray) -> np.ndarray:
    """φ(x_p) = x_p + Σ_a N_a(x_p) u_a."""
    return points + interpolate(sf, u).reshape(points.shape)


def deformation_gradient(sf: ShapeFunctions, u: np.ndarray) -> np.ndarray:
    """ΔF_p = I + Σ_a u_a ⊗ ∇N_a(x_p), (P, dim, dim), for nodal displacements ``u``."""
    u2 = u.reshape(u.shape[0], -1)
    dF = gradient(sf, u2)
    d = sf.dim
    dF[:, np.arange(d), np.arange(d)] += 1.0
    return dF


@nb.njit(parallel=True, cache=True)
def _nonaffine(indptr, indices, values, nodes, points, u, up, G, w, n_nodes, nchunks):
    """out[a] = Σ_p w_p N_a(x_p) r_ap, r_ap = u_a − u_p − G_p (x_a − x_p)."""
    P = indptr.shape[0] - 1
    d = nodes.shape[1]
    part = np.zeros((nchunks, n_nodes, d))
    size = (P + nchunks - 1) // nchunks
    for ch in nb.prange(nchunks):
        for p in range(ch * size, min((ch + 1) * size, P)):
            for j in range(indptr[p], indptr[p + 1]):
                a = indices[j]
                c = w[p] * values[j]
                for i in range(d):
                    r = u[a, i] - up[p, i]
                    for k in range(d):
                        r -= G[p, i, k] * (nodes[a, k] - points[p, k])
                    part[ch, a, i] += c * r
    return part


def nonaffine_residual(sf: ShapeFunctions, nodes: np.ndarray, points: np.ndarray,
                       u: np.ndarray, dF: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Σ_p w_p N_a(x_p) r_ap at every node, with r_ap = u_a − φ-part: the departure of each
    node–point offset from its affinely mapped value, r_ap = (x_a + u_a − φ(x_p)) −
    ΔF_p (x_a − x_p) (Weißenfels & Wriggers, CMAME 2018). It vanishes for every affine nodal
    motion (linear consistency), and Σ_a of it is zero (partition of unity), so a force built
    on it changes neither momentum nor affine modes."""
    d = sf.dim
    up = interpolate(sf, u)
    G = np.ascontiguousarray(dF - np.eye(d))
    return _reduce(_nonaffine(sf.indptr, sf.indices, sf.values,
                              np.ascontiguousarray(nodes, dtype=np.float64),
                              np.ascontiguousarray(points, dtype=np.float64),
                              np.ascontiguousarray(u, dtype=np.float64), up, G,
                              np.ascontiguousarray(weights, dtype=np.float64), sf.n_nodes,
                              SCATTER_CHUNKS))


# --- push-forward rules, exact per particle (docs/theory.md §1.5) ------------------------------

@nb.njit(inline="always")
def adjugate3(m00, m01, m02, m10, m11, m12, m20, m21, m22):  # pragma: no cover - compiled
    """The adjugate of a 3 × 3 matrix, row-major (its columns are the cross products of the rows
    two by two: adj M = det M · M⁻¹), each entry a difference of two rounded products. Inlined
    into the kernels that invert a matrix or take a simplex's volume gradient; unused entries
    are dropped by the compiler."""
    return (m11 * m22 - m12 * m21, m02 * m21 - m01 * m22, m01 * m12 - m02 * m11,
            m12 * m20 - m10 * m22, m00 * m22 - m02 * m20, m02 * m10 - m00 * m12,
            m10 * m21 - m11 * m20, m01 * m20 - m00 * m21, m00 * m11 - m01 * m10)


@nb.njit(parallel=True, cache=True)
def _det(F, out):
    d = F.shape[1]
    for p in nb.prange(F.shape[0]):
        if d == 1:
            out[p] = F[p, 0, 0]
        elif d == 2:
            out[p] = F[p, 0, 0] * F[p, 1, 1] - F[p, 0, 1] * F[p, 1, 0]
        else:
            out[p] = (F[p, 0, 0] * (F[p, 1, 1] * F[p, 2, 2] - F[p, 1, 2] * F[p, 2, 1])
                      - F[p, 0, 1] * (F[p, 1, 0] * F[p, 2, 2] - F[p, 1, 2] * F[p, 2, 0])
                      + F[p, 0, 2] * (F[p, 1, 0] * F[p, 2, 1] - F[p, 1, 1] * F[p, 2, 0]))


def determinant(F: np.ndarray) -> np.ndarray:
    """det F_p for a stack of (P, d, d) matrices, d ≤ 3."""
    out = np.empty(F.shape[0])
    _det(np.ascontiguousarray(F), out)
    return out


@nb.njit(parallel=True, cache=True)
def _compose(A, B, out):
    d = A.shape[1]
    for p in nb.prange(A.shape[0]):
        for i in range(d):
            for j in range(d):
                acc = A[p, i, 0] * B[p, 0, j]
                for k in range(1, d):
                    acc += A[p, i, k] * B[p, k, j]
                out[p, i, j] = acc


def compose(dF: np.ndarray, F: np.ndarray) -> np.ndarray:
    """ΔF_p F_p for stacks of (P, d, d) matrices: the deformation gradient pushed forward by
    the step's, F_{n+1} = ΔF F_n. One pass (numpy's stacked matmul calls BLAS per point:
    19 ms for 1e5 points on one core, this kernel about 1 ms)."""
    out = np.empty(F.shape)
    _compose(np.ascontiguousarray(dF, dtype=np.float64),
             np.ascontiguousarray(F, dtype=np.float64), out)
    return out


def push_volume(volume: np.ndarray, dF: np.ndarray) -> np.ndarray:
    """0-current: V ← det(ΔF) V (mass is unchanged, so ρ = m/V follows)."""
    return determinant(dF) * volume


def push_deformation(F: np.ndarray, dF: np.ndarray) -> np.ndarray:
    """0-current with deformation: F ← ΔF F."""
    return np.einsum("pij,pjk->pik", dF, F)


def push_line(xi: np.ndarray, dF: np.ndarray) -> np.ndarray:
    """1-current: line element ξ ← ΔF ξ (the Burgers vector it carries is unchanged)."""
    return np.einsum("pij,pj->pi", dF, xi)


def push_area(area: np.ndarray, dF: np.ndarray) -> np.ndarray:
    """2-current: vector area A ← det(ΔF) ΔF⁻ᵀ A = cof(ΔF) A (Nanson's formula)."""
    inv_t = np.linalg.inv(dF).transpose(0, 2, 1)
    return determinant(dF)[:, None] * np.einsum("pij,pj->pi", inv_t, area)
