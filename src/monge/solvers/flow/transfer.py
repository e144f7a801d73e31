"""The velocity transfers between material points and nodes, and the kick (docs/theory.md §5.2,
§5.4, §5.14; docs/flow.md "Velocity transfer").

``transfer = "nodal"`` is OTM's own form (the default when every body is a solid): the nodes
carry their momentum from step to step, the discrete Euler–Lagrange equations of the action with
the lumped mass of each step (Li, Habbal & Ortiz, IJNME 83 (2010) 1541). ``"apic"`` (Jiang,
Schroeder & Teran, J. Comput. Phys. 338 (2017) 137; the default with fluids) and ``"flip"``
project it from the points at every step. The velocity then lives on the material points (as in
MPM), so that momentum survives reconnection: Σ_p m_p v_p changes only by Δt Σ_a f_a, and a
uniform translation is kept exactly (l_a/m_a = v by the partition of unity).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from monge.core.shape import ShapeFunctions
from monge.core.sums import SERIAL, Sums
from monge.core.transport import gradient, interpolate, scatter
from monge.solvers.flow.state import Model, State

# A node keeps at least this fraction of its initial lumped mass as its inertia (see inertia).
INERTIA_FLOOR = 0.1
# A node whose lumped mass falls below this fraction of its initial one moves with the
# material it touches (see carry_nodal_momentum).
ORPHAN = 0.01


def kinetic(mass: np.ndarray, v: np.ndarray) -> float:
    """½ Σ m |v|²."""
    return 0.5 * float(np.sum(mass[:, None] * v**2))


def inertia(model: Model, m_a: np.ndarray) -> np.ndarray:
    """The nodal inertia of the nodal transfer: the lumped mass, but at least a tenth of the
    initial one (docs/theory.md §5.14). Where eigenerosion has taken nearly all the material of
    a node, or a fold of the surface has left a node behind the points (the upper side of a
    Taylor rod's lip: a node at 1e-4 of its initial mass), the little mass left would give it
    a tiny inertia under forces that do not shrink as fast: such nodes reached 3–4× the impact
    speed, set the time step and, flying off along the wall, the measured foot radius (12 mm
    against 7.3 mm). This is selective mass scaling, as explicit codes do for their stable step
    (the momentum l_a = m̃_a v_a is carried and updated by the forces, so Σ_a l_a stays exact;
    the kinetic energy is ½ Σ l_a²/m̃_a)."""
    return np.maximum(m_a, model.inertia_floor)


def momentum(sf: ShapeFunctions, state: State) -> np.ndarray:
    """Nodal momentum l_a = Σ_p N_a(x_p) m_p (v_p + C_p (x_a − x̄_p)) (C = 0 for FLIP): its
    sum over the nodes is Σ_p m_p v_p exactly, as Σ_a N_a (x_a − x̄_p) = 0."""
    m = state.mass
    if state.velocity_gradient is None:
        return scatter(sf, m[:, None] * state.velocity)
    C = state.velocity_gradient
    d = C.shape[1]
    # x̄_p = Σ_a N_a x_a rather than x_p: equal up to the Newton tolerance of the shape
    # functions, and with x̄_p the sum Σ_a l_a = Σ_p m_p v_p holds to round-off.
    xbar = interpolate(sf, state.nodes)
    w = np.empty((m.shape[0], d + d * d))
    _apic_weights(m, np.ascontiguousarray(state.velocity), np.ascontiguousarray(C), xbar, w)
    both = scatter(sf, w)
    return both[:, :d] + np.matmul(both[:, d:].reshape(-1, d, d), state.nodes[:, :, None])[:, :, 0]


@nb.njit(parallel=True, cache=True)
def _apic_weights(m, v, C, xbar, out):  # pragma: no cover - compiled
    """What :func:`momentum` scatters: out[p, :d] = m_p v_p − m_p C_p x̄_p and out[p, d:] =
    m_p C_p (row-major), in one pass (numpy's products of (P, d, d) stacks took 9 of a 3D flow
    step's 270 ms on two threads)."""
    P, d = v.shape
    for p in nb.prange(P):
        mp = m[p]
        for i in range(d):
            acc = 0.0
            for j in range(d):
                mc = mp * C[p, i, j]
                out[p, d + d * i + j] = mc
                acc += mc * xbar[p, j]
            out[p, i] = mp * v[p, i] - acc


def to_nodes(state: State, m_a: np.ndarray, m_live: np.ndarray,
             sums: Sums = SERIAL) -> tuple[np.ndarray, float]:
    """(v_a^{n−½}, the kinetic energy lost on the way): the nodes' velocity l_a/m_a, with the
    momentum they carry (nodal) or projected from the points (:func:`momentum`); ``m_a`` the
    nodal inertia, ``m_live`` the points' mass less the debris'. APIC keeps only the affine part
    of the points' velocity field: that loss is booked here, the one back to the points in
    :func:`points_loss`; its nodal part counts the nodes ``sums`` owns (monge.core.sums)."""
    nodal = state.node_momentum is not None
    safe = np.where(m_a > 0, m_a, 1.0)
    l_a = state.node_momentum if nodal else momentum(state.sf, state)
    v_old = l_a / safe[:, None]
    loss = 0.0 if nodal else kinetic(m_live, state.velocity) - 0.5 * float(
        np.sum(sums.own(l_a * v_old)))
    return v_old, loss


def kick(v_old: np.ndarray, f: np.ndarray, m_a: np.ndarray, dt_kick: float) -> np.ndarray:
    """Central difference with a variable step: v_a^{n+½} = v_a^{n−½} + Δt_kick f_a/m_a with
    Δt_kick = ½(Δt_old + Δt); the first one is a half kick from v(0) (Li, Habbal & Ortiz 2010,
    eq. (27); docs/theory.md eq. (5.2))."""
    safe = np.where(m_a > 0, m_a, 1.0)
    return v_old + (dt_kick / safe)[:, None] * f


def to_points(model: Model, state: State, v_old: np.ndarray, v_new: np.ndarray,
              debris: np.ndarray | None = None, v_debris: np.ndarray | None = None
              ) -> tuple[np.ndarray, np.ndarray | None]:
    """The points' new velocity v_p^{n+½} (and C_p for APIC) from the nodal one, with the old
    shape functions (docs/theory.md §5.4); the ``debris`` keeps its own, ``v_debris``, and no
    affine part (it has no nodes)."""
    sf = state.sf
    d = model.dim
    C = None
    if state.node_momentum is not None:
        vel = interpolate(sf, v_new)  # what the points see; the momentum stays on the nodes
    elif state.velocity_gradient is not None:
        # APIC (Jiang et al. 2017): the point takes the nodal velocity field back with its
        # affine part, v_p = Σ N_a v_a, C_p = Σ v_a ⊗ ∇N_a. With ``flip`` = α > 0, the part of
        # v_p that the nodes did not see is kept in proportion α (v_p ← Σ N_a v_a + α (v_p −
        # Σ N_a v_a^old), after Fei et al., ACM Trans. Graph. 40 (2021) 1): less dissipation,
        # the same exact momentum.
        alpha = model.case.discretization.flip
        vel = interpolate(sf, v_new if alpha == 0.0 else np.concatenate([v_new, v_old], 1))
        if alpha != 0.0:
            vel = vel[:, :d] + alpha * (state.velocity - vel[:, d:])
        C = np.ascontiguousarray(gradient(sf, v_new).reshape(vel.shape[0], d, d))
    else:
        dv = interpolate(sf, v_new - v_old)
        flip = model.case.discretization.flip
        if flip == 1.0:
            vel = state.velocity + dv
        else:
            vel = flip * (state.velocity + dv) + (1.0 - flip) * interpolate(sf, v_new)
    if debris is not None:
        vel[debris] = v_debris
        if C is not None:
            C[debris] = 0.0
    return vel, C


def points_loss(m_a: np.ndarray, v_new: np.ndarray, m_live: np.ndarray,
                vel: np.ndarray, sums: Sums = SERIAL) -> float:
    """The kinetic energy lost from the nodes back to the points (APIC, FLIP); the nodes'
    part over the nodes ``sums`` owns."""
    return 0.5 * float(np.sum(sums.own(m_a[:, None] * v_new**2))) - kinetic(m_live, vel)


def half_kick_loss(f: np.ndarray, v_old: np.ndarray, v_prev: np.ndarray, dt_kick: float,
                   sums: Sums = SERIAL) -> float:
    """The part of a transfer's loss that K = ½ Σ m v² at the half steps does not see:
    ½ Δt_kick Σ_a f_a·(v_a^{n−½} − v_a^{n−½,−}), ``v_prev`` the nodes' velocity the last
    kick left (v^{n−½,−}), ``v_old`` the one the transfer gave them (v^{n−½}), ``f`` the
    forces of the kick; its nodal sum over the nodes ``sums`` owns.

    Central difference conserves E = K(vⁿ) + U(xⁿ) with vⁿ = v^{n−½} + ½Δt fⁿ/m to O(Δt²)
    (Hairer, Lubich & Wanner, Acta Numerica 12 (2003) 399, §4), while the ledger counts
    K(v^{n−½}) = K(vⁿ) − ½Δt fⁿ·v^{n−½} + O(Δt²). Without transfers that offset telescopes
    (the error of E stays bounded); a transfer that changes v^{n−½} by Δv changes K(vⁿ)
    by ΔK(v^{n−½}) + ½Δt fⁿ·Δv, and the second part, booked nowhere, added up step after
    step: −15.8 J of the −18.2 J residual of sloshing_2d at h = 0.08, t = 0.5 s, cfl 0.3
    (docs/flow.md "Energy accounting"). Returned as a loss (> 0: energy lost)."""
    return -0.5 * dt_kick * float(np.sum(sums.own(f * (v_old - v_prev))))


def transfer_heat(state: State, m_live: np.ndarray, v_old: np.ndarray, v_new: np.ndarray,
                  vel: np.ndarray, energy: np.ndarray, limit: float) -> np.ndarray:
    """The kinetic energy the two transfers of this step (APIC, FLIP) took from each point, per
    unit mass: the heat that keeps it in the total energy (docs/flow.md "Transfer heat").

    The projections point → node → point dissipate kinetic energy at a rate that does not
    vanish with h at a shock (the non-affine part of the velocity there is O(Δu) over a fixed
    number of points, and a point spends a fixed number of steps in the shock at a fixed CFL
    number). Lost from E, it makes the scheme non-conservative in energy, and the shocked
    state misses the Rankine–Hugoniot jump by an h-independent amount (Hou & LeFloch, Math.
    Comp. 62 (1994) 497); kept as heat, total energy is conserved, as in the compatible
    Lagrangian schemes (Caramana, Burton, Shashkov & Whalen, J. Comput. Phys. 146 (1998) 227).

    With the old shape functions N_ap and nodes x_a, δ_ap = x_a − x̄_p, l_a = Σ_p N_ap m_p
    (v_p + C_p δ_ap) and m_a = Σ_p N_ap m_p, the losses of :func:`to_nodes` and
    :func:`points_loss` split exactly over the points:

        point → node:  ½ m_p (Σ_a N_ap |v_p − v_a^{n−½}|² − 2 Σ_a N_ap v_a^{n−½}·C_p δ_ap),
        node → point:  ½ m_p (Σ_a N_ap |v_a^{n+½}|² − |v_p|² − 2 c·(Σ_a N_ap v_a^{n+½} − v_p)),

    v_p the new velocity in the second and c the points' mean velocity (the term with c sums
    to zero, as the transfers conserve momentum; it makes the split Galilean invariant, and it
    is zero for APIC and PIC). A point's share can be negative: K counts v_p and not the affine
    part C_p δ that APIC carries, which it stores in one step and gives back in the next, and
    which grows where the supports stretch. The cooling of a point in one step is limited to
    the fraction ``limit`` of its specific internal energy ``energy`` (the solver passes
    cfl/30): the shares of regular flows scale with the step and stay below 0.02 cfl (measured
    in Sod 1D/2D/3D and Toro's test 3 at cfl = 0.1–0.9), while the singular start of Toro's
    123 problem, a velocity jump of 4 between two points, asks for more at every step, and,
    given it, cooled the near vacuum to p = −0.027 (limited to half of e per step, to 1.6e-7
    against the exact 1.9e-3). What the limit leaves out stays in the ledger's
    ``transfer_loss``; below it, Σ_p m_p · heat_p is the ledger's loss of the step to
    round-off. ``m_live`` is the points' mass less the debris' (debris gets no heat)."""
    d = v_old.shape[1]
    C = state.velocity_gradient
    cols = [v_old, v_new, np.sum(v_old**2, axis=1)[:, None], np.sum(v_new**2, axis=1)[:, None]]
    if C is not None:
        # Nodes relative to their mean: Σ_a N_ap δ_ap = 0 makes the shift exact, and it keeps
        # M − w ⊗ x̄ below from cancelling large coordinates.
        x = state.nodes - state.nodes.mean(axis=0)
        cols += [x, (v_old[:, :, None] * x[:, None, :]).reshape(-1, d * d)]
    got = interpolate(state.sf, np.concatenate(cols, axis=1))
    c = (m_live @ vel) / max(float(m_live.sum()), 1e-300)
    heat = np.empty(got.shape[0])
    _heat(got, np.ascontiguousarray(state.velocity),
          np.empty((0, d, d)) if C is None else np.ascontiguousarray(C),
          np.ascontiguousarray(vel), c, m_live, state.mass, energy, float(limit), heat)
    return heat


@nb.njit(parallel=True, cache=True)
def _heat(got, v, C, vel, c, m_live, mass, energy, limit, heat):  # pragma: no cover
    """The per-point shares of :func:`transfer_heat` from the interpolated columns ``got``
    (Σ_a N_ap of v_a^old, v_a^new, |v_a^old|², |v_a^new|², and with C (APIC) x_a and
    v_a^old ⊗ x_a), in one pass over the points."""
    P, d = v.shape
    apic = C.shape[0] > 0
    for p in nb.prange(P):
        lost = 0.0
        for i in range(d):  # Σ_a N_ap |v_p − v_a|² = |v_p|² − 2 v_p·w_old + Σ N |v_a|²
            lost += v[p, i] * (v[p, i] - 2.0 * got[p, i])
        lost += got[p, 2 * d]
        if apic:
            acc = 0.0  # Σ_a N_ap v_a·C_p δ_ap = C_p : (Σ N v_a ⊗ x_a − w_old ⊗ x̄_p)
            for i in range(d):
                for j in range(d):
                    acc += C[p, i, j] * (got[p, 3 * d + 2 + d * i + j]
                                         - got[p, i] * got[p, 2 * d + 2 + j])
            lost -= 2.0 * acc
        vv = 0.0
        wc = 0.0
        for i in range(d):
            vv += vel[p, i] * vel[p, i]
            wc += (got[p, d + i] - vel[p, i]) * c[i]
        lost += got[p, 2 * d + 1] - vv - 2.0 * wc
        h = 0.5 * m_live[p] * lost / mass[p] if m_live[p] > 0 else 0.0
        heat[p] = max(h, -limit * max(energy[p], 0.0))


def carry_nodal_momentum(model: Model, state: State, sf: ShapeFunctions, node_mass: np.ndarray,
                         m_a: np.ndarray, v_new: np.ndarray, vel: np.ndarray,
                         fresh: np.ndarray | None) -> tuple[np.ndarray, float]:
    """(l_a^{n+½} on the new supports ``sf``, the kinetic energy this loses), nodal transfer.

    The nodes keep their velocity through the reconnection (the material they move with
    keeps its velocity), with the new lumped mass ``node_mass`` (``m_a`` the old inertia); the
    momentum this moves between nodes, Σ_a Δm_a v_a (second order in the relative motion of
    points and nodes), is given back by a uniform shift, so that Σ_a l_a changes only by the
    forces. The points ``fresh``ly eroded in this step leave the nodes with the velocity
    ``vel`` they had from them (docs/theory.md §5.4, §5.13)."""
    sums = model.sums  # the sums over the nodes: each once, over every rank (monge.core.sums)
    m_new = inertia(model, node_mass)
    l_new = m_new[:, None] * v_new
    orphan = node_mass < model.orphan_mass
    if sums.any(orphan.any()):  # its scatter is completed over the ranks: all take it
        # A node that has (nearly) lost its material — left behind where the surface of
        # a Taylor rod's lip folds — feels forces ∝ N_a, tiny, over its floored inertia,
        # and a compressed neighbour pushes it outward harder the farther it is (∇N_a/N_a
        # grows with the distance): such nodes flew off at 700 m/s. It moves with the
        # material it still touches (its points' mass-weighted velocity, or rests if it
        # touches none); the shift below keeps Σ l_a, and the loss books the energy.
        i = np.flatnonzero(orphan)
        mv = scatter(sf, state.mass[:, None] * vel)[i]
        held = node_mass[i] > 0
        l_new[i] = np.where(held[:, None], m_new[i, None] * mv
                            / np.where(held, node_mass[i], 1.0)[:, None], 0.0)
    loss = 0.0
    target = sums.gsum(sums.own(m_a[:, None] * v_new).sum(axis=0))
    if fresh is not None:
        target -= sums.gsum(state.mass[fresh] @ vel[fresh])
        loss -= kinetic(state.mass[fresh], vel[fresh])
    excess = sums.gsum(sums.own(l_new).sum(axis=0)) - target
    l_new -= m_new[:, None] * (excess / max(sums.gsum(sums.own(m_new).sum()), 1e-300))
    loss += 0.5 * float(np.sum(sums.own(m_a[:, None] * v_new**2))) - 0.5 * float(
        np.sum(sums.own(l_new**2 / np.where(m_new > 0, m_new, np.inf)[:, None])))
    return l_new, loss
