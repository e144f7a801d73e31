r"""The time step: incremental minimisation, push-forward, remeshing, a new transport map.

docs/theory.md §6.3 (the incremental principle of Mielke & Ortiz, ESAIM: COCV 14 (2008) 494),
§6.4 (the push-forward, eq. 6.2), §6.8 (solving one step) and §6.9 (remeshing).  A step of
size dt is covered by accepted increments; each one

1. takes the glide planes of the monopoles (:func:`~monge.solvers.dislocations.glide.
   glide_normals`, cross-slip of screw parts),
2. minimises the incremental functional over the nodal displacements
   (:func:`~monge.solvers.dislocations.kinetics.minimise_step`),
3. pushes the monopoles forward by the map (:func:`monge.core.lines.push_forward`),
4. re-spaces stretched lines and splits, merges or removes monopoles (:func:`remesh_lines`),
5. picks new nodes and builds the stencil of the new configuration (:func:`retransport`).

The step needs no stability limit on dt: it is cut into substeps where the displacement
exceeds transport.max_step or where the minimiser fails (the functional is convex only for dt
below 1/|lambda| of a physically unstable mode, as in a supercritical source), or where a line
element would turn by more than transport.max_turn (next to the pins of a Frank-Read source
past its semicircle).  The energies after the step are recorded in the state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from monge.core.lines import (
    NodelessMonopole,
    cycles,
    line_order,
    push_forward,
    remesh,
    respace,
    wildest_row,
)
from monge.core.lines.remesh import close_lines, drop_lines
from monge.core.lines.stencil import CLOSED_RTOL
from monge.core.threads import small_on_one_thread
from monge.errors import NumericalError
from monge.solvers.dislocations import measure
from monge.solvers.dislocations.energies import applied_work, configuration_energy
from monge.solvers.dislocations.glide import glide_normals
from monge.solvers.dislocations.kinetics import minimise_step
from monge.solvers.dislocations.measure import remesh_measure
from monge.solvers.dislocations.model import EnergyRecord, Model, State, interacting
from monge.solvers.dislocations.transport import transport_nodes, transport_stencil

__all__ = ["MAX_CUTS", "Increment", "absorb", "increment", "remesh_lines", "retransport",
           "step"]

MAX_CUTS = 16  # consecutive cuts of an increment before the step is a NumericalError
# Accepted substeps of one step before it is a NumericalError: a dt far above what the
# displacement and turn limits allow would otherwise run for hours inside one step, out of
# reach of --max-steps.
MAX_SUBSTEPS = 10_000
MAX_LONE_NODES = 64  # stray monopoles made nodes of their own in one retransport


@dataclass(frozen=True)
class Increment:
    """An accepted increment: the pushed-forward positions and line elements, the glide-plane
    normals it used, the minimiser's iterations and the cross-slips."""

    x: np.ndarray
    xi: np.ndarray
    normals: np.ndarray
    iterations: int
    cross_slips: int


def _reverses_or_stretches(xi0: np.ndarray, xi1: np.ndarray) -> bool:
    """A line element that is no longer finite, reverses, or changes its length by more than
    a factor 3."""
    l0 = np.linalg.norm(xi0, axis=1)
    l1 = np.linalg.norm(xi1, axis=1)
    return not (np.all(np.isfinite(xi1)) and np.all(np.einsum("ai,ai->a", xi1, xi0) > 0)
                and np.all(l1 < 3 * l0) and np.all(l1 > l0 / 3))


def _largest_turn(xi0: np.ndarray, xi1: np.ndarray) -> float:
    """The largest angle (degrees) by which a line element turned.

    The push-forward is linear in u: a line element turned by theta in one step comes out
    with an error of order theta^2 (stretched instead of rotated), and next to a pin, where
    the line turns about a fixed point, the monopoles turn by their displacement over their
    distance from it; such steps are cut (they let the line elements drift off the line
    through the positions, which left the line unrecoverable soon after a source's
    semicircle)."""
    l0 = np.linalg.norm(xi0, axis=1)
    l1 = np.linalg.norm(xi1, axis=1)
    cosang = np.einsum("ai,ai->a", xi1, xi0) / (l0 * l1)
    return float(np.degrees(np.arccos(np.clip(cosang.min(), -1.0, 1.0)))) if cosang.size else 0.0


def increment(model: Model, st: State, dt: float) -> Increment | float | None:
    """One increment of size dt (no remeshing), or, when it is too big, the factor by which it
    exceeds transport.max_step or max_turn (None: line elements reverse or stretch by more
    than 3).  Raises NumericalError where the minimiser fails (docs/theory.md §6.8)."""
    tr = model.case.transport
    normals, switched = glide_normals(model, st.x, st.b, st.xi, st.normals,
                                      st.interacting)
    u, info = minimise_step(model, st, normals, dt)
    if info.max_displacement > tr.max_step * tr.max_spacing:
        return info.max_displacement / (tr.max_step * tr.max_spacing)
    x, xi = push_forward(st.stencil, st.x, st.xi, u)
    check = slice(None)
    if tr.topology_changes:
        # the short bridges a reconnection leaves stand across a cusp that opens: they turn
        # and stretch fast, and are merged into the lines at once; the limits apply to the
        # lines themselves (line-based: a 0.05 a bridge on the cusp of a loop just emitted by
        # a Frank-Read source cut the step to 1e-4 of dt, 10 000 substeps)
        check = np.linalg.norm(st.xi, axis=1) >= min(tr.min_spacing, tr.capture_radius)
    if _reverses_or_stretches(st.xi[check], xi[check]):
        return None
    turn = _largest_turn(st.xi[check], xi[check])
    if turn > tr.max_turn and st.inert.any():
        turn = _largest_turn(*(v[_off_pins(st, tr, check)] for v in (st.xi, xi)))
    if turn > tr.max_turn:
        return turn / tr.max_turn
    return Increment(x, xi, normals, info.iterations, switched)


def _off_pins(st: State, tr, check) -> np.ndarray:
    """The monopoles of ``check`` farther than max_spacing from a point pin (a pinned
    monopole shorter than min_spacing) of a source with inert arms.

    Such a source wraps round its pins as a line does round a point obstacle: the first free
    monopoles, a fraction of a spacing from the pin, turn about it by v dt / r, whatever the
    step, and cutting the step for them stalled the run in substeps (measured, L = 20 a at
    1.4 tau_HL: 1 725 substeps by h = 1.7 L).  With elastic arms the turn limit stays on
    them: there the corner's stress over-turned them against the line through the positions
    (docs/dislocations.md "Frank-Read source"), which the limit is there to stop."""
    keep = np.zeros(st.x.shape[0], bool)
    keep[check] = True
    length = np.linalg.norm(st.xi, axis=1)
    pins = st.x[st.pinned & (length < tr.min_spacing)
                & np.isin(st.line, np.unique(st.line[st.inert]))]
    if pins.shape[0]:
        d = np.min(np.linalg.norm(st.x[:, None, :] - pins[None, :, :], axis=2), axis=1)
        keep &= (d > tr.max_spacing) | st.pinned
    return keep


def _carried(st: State) -> dict:
    """The per-monopole arrays that remeshing carries along with (x, b, xi)."""
    return {"normals": st.normals, "pinned": st.pinned, "line": st.line,
            "velocity": st.velocity, "node": st.node, "inert": st.inert}


def _with(st: State, x, b, xi, arrays: dict, totals) -> State:
    """``st`` with new monopoles (and their carried arrays) and totals."""
    return replace(st, x=x, b=b, xi=xi, normals=arrays["normals"], pinned=arrays["pinned"],
                   line=arrays["line"], velocity=arrays["velocity"], node=arrays["node"],
                   inert=arrays["inert"], totals=totals)


def _respace(model: Model, st: State, x, b, xi, arrays):
    """Re-space the stretched lines along their curves (docs/theory.md §6.9) and record the
    energy jump of the re-discretisation, relative to the energy."""
    tr = model.case.transport
    x, b, xi, arrays, respaced = respace(x, b, xi, arrays, max_spacing=tr.max_spacing,
                                         target=tr.target_spacing)
    totals = st.totals.add(respaced=respaced)
    if respaced:
        e0 = sum(configuration_energy(model, st.x, st.b, st.xi, st.interacting)[:2])
        e1 = sum(configuration_energy(model, x, b, xi, interacting(arrays["inert"]))[:2])
        totals = totals.respace_change(abs(e1 - e0) / max(abs(e0), 1e-300))
    return x, b, xi, arrays, respaced, totals


def remesh_lines(model: Model, st: State) -> State:
    """Re-space stretched lines, then split long, merge short and remove collapsed monopoles
    (:mod:`monge.core.lines.respace`, :mod:`monge.core.lines.remesh`; docs/theory.md §6.9);
    with ``transport.reconnect``, annihilate opposite monopoles that meet, remove the debris
    and close the lines left open (:func:`monge.core.lines.remesh.close_lines`)."""
    tr = model.case.transport
    if not tr.remesh:
        return st
    if tr.scheme == "line-free":
        return _remesh_measure(model, st)
    x, b, xi = st.x, st.b, st.xi
    arrays = _carried(st)
    respaced = 0
    totals = st.totals
    if tr.respace:
        x, b, xi, arrays, respaced, totals = _respace(model, st, x, b, xi, arrays)
    annihilated = 0
    if tr.reconnect:
        # the topology changes come from the measure in this scheme too: opposite monopoles
        # that meet annihilate into the two bridges of measure.reconnect, and the lines are
        # recovered across them at the next ordering (a Frank-Read source pinches off its loop)
        x, b, xi, arrays, annihilated = measure.reconnect(x, b, xi, arrays, tr.capture_radius)
    x, b, xi, arrays, stats = remesh(
        x, b, xi, arrays, max_spacing=tr.max_spacing, min_spacing=tr.min_spacing,
        collapse_length=2 * math.pi * tr.collapse_radius)
    debris, lost = 0, 0.0
    if annihilated:
        # after the splits and merges: a merge next to the bridges can close a piece of two
        # or three monopoles on itself (examples/dipole_annihilation.toml, line-based)
        x, b, xi, arrays, debris, lost = _remove_debris(x, b, xi, arrays, tr)
    closed = 0.0
    if tr.reconnect:
        # the bridges are chords between positions, the lines' elements are not quite: the
        # lines a reconnection joined are open by opposite amounts until closed here (also
        # where a stretch whose order was lost for a while joins its line again)
        labels = _line_labels(x, b, xi, arrays)
        xi, closed = close_lines(xi, b, labels, arrays["pinned"], rtol=CLOSED_RTOL)
        if closed and close_lines(xi, b, labels, arrays["pinned"], rtol=CLOSED_RTOL)[1] > 0:
            # a line stays open: its balance is on debris (strays, pieces out of order)
            x, b, xi, arrays, n, gone = _remove_debris(x, b, xi, arrays, tr)
            if n:
                debris, lost = debris + n, lost + gone
                xi, _ = close_lines(xi, b, _line_labels(x, b, xi, arrays), arrays["pinned"],
                                    rtol=CLOSED_RTOL)
    if (stats.splits == stats.merges == stats.removed == respaced == annihilated == 0
            and closed == 0.0):
        return st
    totals = totals.add(splits=stats.splits, merges=stats.merges,
                        removed=stats.removed + debris,
                        removed_content=stats.removed_content + lost, annihilations=annihilated)
    return _with(st, x, b, xi, arrays, totals)


def _remove_debris(x, b, xi, arrays, tr):
    """After a reconnection in the line-based scheme: the pieces that an annihilated stretch
    leaves between the lines (bridges that found no line to join: cycles of fewer than four
    monopoles or shorter than the collapse length, and single monopoles linked to nothing)
    are removed, their content given to the nearest monopole of their Burgers vector, so
    that it stays exact (:func:`monge.solvers.dislocations.measure.remove_collapsed`)."""
    labels = _line_labels(x, b, xi, arrays)
    return measure.remove_collapsed(x, b, xi, arrays, 2 * math.pi * tr.collapse_radius,
                                    2.0 * tr.max_spacing, labels=labels)


def _cycle_labels(x, b, xi, line, pinned):
    """The cycles of the recovered line order: (the cycle each monopole lies on, -1 off the
    cycles; the successors; the cycles)."""
    succ = line_order(x, xi, b, line, pinned)
    found, _ = cycles(succ)
    labels = np.full(x.shape[0], -1, np.int64)
    for k, cyc in enumerate(found):
        labels[cyc] = k
    return labels, succ, found


def _line_labels(x, b, xi, arrays) -> np.ndarray:
    """The lines of the line-based scheme as labels: one per cycle of the recovered order and
    one per single monopole linked to nothing, -1 on the rest (open pieces)."""
    labels, succ, found = _cycle_labels(x, b, xi, arrays["line"], arrays["pinned"])
    pred = np.zeros(x.shape[0], bool)
    pred[succ[succ >= 0]] = True
    alone = np.flatnonzero((succ < 0) & ~pred)
    labels[alone] = len(found) + np.arange(alone.size)
    return labels


def absorb(model: Model, st: State) -> State:
    """The loops that the sink (``[sink]``) absorbs: every line (a cycle of the line-based
    scheme, a cluster of the measure in the line-free one) without pins that lies wholly
    outside the sink's sphere is removed, its residual content (zero for a closed loop up to
    round-off) given to the nearest line of its Burgers vector so that the content stays
    exact; the applied work it had done is kept in ``absorbed_work``
    (docs/dislocations.md "Sink")."""
    sink = model.case.sink
    if sink is None or st.x.shape[0] == 0:
        return st
    centre = np.asarray(sink.center, float)
    if not np.any(np.linalg.norm(st.x - centre, axis=1) > sink.radius):
        return st
    arrays = _carried(st)
    tr = model.case.transport
    if tr.scheme == "line-free":
        lab, held = measure.clusters(st.x, st.b, 2.0 * tr.max_spacing), st.pinned
    else:
        lab, held = measure.hold_open(_line_labels(st.x, st.b, st.xi, arrays), st.pinned)
    dead = measure.outside_sphere(st.x, lab, held, centre, sink.radius)
    if not np.any(dead):
        return st
    work = applied_work(st.x[dead], st.b[dead], st.xi[dead], model.sigma)
    loops = int(np.unique(lab[dead]).size)
    x, b, xi, arrays, removed, lost = drop_lines(st.x, st.b, st.xi, arrays, lab, dead,
                                                   st.pinned)
    totals = st.totals.add(absorbed=loops, absorbed_monopoles=removed, removed_content=lost,
                           absorbed_work=work)
    return _with(st, x, b, xi, arrays, totals)


def _remesh_measure(model: Model, st: State) -> State:
    """The line-free remeshing: reconnection (annihilation), junctions, splits, merges and
    removal of collapsed clusters on the measure (:mod:`monge.solvers.dislocations.measure`)."""
    tr = model.case.transport
    arrays = _carried(st)
    x0, xi0 = st.x, st.xi
    if tr.smooth > 0.0:
        xi0 = measure.smooth_line_elements(st.x, st.b, st.xi, st.pinned,
                                           2.5 * tr.max_spacing, tr.smooth, st.normals)
    if tr.resync > 0.0:
        x0 = measure.resync_positions(st.x, st.b, xi0, st.pinned, 2.5 * tr.max_spacing,
                                      tr.resync)
    x, b, xi, arrays, stats = remesh_measure(
        x0, st.b, xi0, arrays, max_spacing=tr.max_spacing, min_spacing=tr.min_spacing,
        capture=tr.capture_radius, collapse_length=2 * math.pi * tr.collapse_radius,
        junctions=tr.junctions, annihilate=tr.reconnect)
    if (x.shape[0] == st.x.shape[0] and stats == type(stats)() and x0 is st.x
            and xi0 is st.xi):
        return st
    totals = st.totals.add(splits=stats.splits, merges=stats.merges, removed=stats.removed,
                           removed_content=stats.removed_content,
                           annihilations=stats.annihilations, junctions=stats.junctions)
    return _with(st, x, b, xi, arrays, totals)


def retransport(model: Model, st: State) -> State:
    """New transport nodes along the lines (keeping the previous ones where they fit) and the
    line stencil of the configuration (docs/theory.md §6.4, §6.9)."""
    node = transport_nodes(model, st.x, st.xi, st.line, st.b, st.pinned, st.node)
    line = st.line
    tr = model.case.transport
    if tr.reconnect and tr.scheme == "line-based":
        line = _cycle_lines(st)
    for _ in range(MAX_LONE_NODES):
        try:
            stencil = transport_stencil(model, st.x, st.b, st.xi, node, st.pinned, line)
        except NodelessMonopole as exc:
            # a monopole left alone beyond the support of every node of its line (a stray
            # one behind the cusp of a loop that a source has just emitted) is its own node
            if node[exc.index]:
                raise
            node = node.copy()
            node[exc.index] = True
            continue
        # a row that its nodes cannot make consistent (core.lines.wildest_row: the first
        # free monopole past a pin, its element across the line) is its own node too
        wild = wildest_row(stencil, st.x, st.xi)
        if wild is None or node[wild]:
            break
        node = node.copy()
        node[wild] = True
    else:
        raise NumericalError(f"more than {MAX_LONE_NODES} monopoles with no transport node "
                             "within their support, or whose stencil row cannot be made "
                             "consistent")
    st = replace(st, node=node, stencil=stencil)
    if st.stencil.shape != model.case.transport.shape:
        st = replace(st, totals=st.totals.add(stencil_fallbacks=1))
    return st


def _cycle_lines(st: State) -> np.ndarray:
    """The lines the stencil closes on their own: each cycle of the line order where every
    monopole of its ``State.line`` label lies on a cycle, else the label as it is.  A
    reconnection leaves ``State.line`` as it was (the Frank-Read source and the loop it emits
    are one label, so that a later annihilation between them can still be ordered across its
    bridges), but closing their columns together let content flow between the two through
    shared nodes while they were near (examples/frank_read_emission.toml: 0.36 a of open
    content on each, 170 time units after the pinch-off, with the lines closed at it)."""
    cyc, _, found = _cycle_labels(st.x, st.b, st.xi, st.line, st.pinned)
    line = np.asarray(st.line, np.int64)
    # a label with a monopole on no cycle keeps its members together (the order is lost
    # there for now, and may come back), and so does one with an open cycle: a class of the
    # stencil that is not a closed line has no column conditions, and its content is not
    # kept (a loop open by 1.5 a, its balance on three monopoles out of order, drifted by
    # 7.8 a in 400 time units)
    length = np.linalg.norm(st.xi, axis=1)
    keep = set(np.unique(line[cyc < 0]).tolist())
    for c in found:
        if (not st.pinned[c].any() and np.linalg.norm(st.xi[c].sum(axis=0))
                > CLOSED_RTOL * length[c].sum()):
            keep.add(int(line[c[0]]))
    cyc[np.isin(line, list(keep))] = -1
    _, fine = np.unique(np.stack([line, cyc], axis=1), axis=0, return_inverse=True)
    return fine.reshape(-1)


def _accept(model: Model, st: State, inc: Increment, h: float, substep: bool) -> State:
    """The state after an accepted increment of size h: moved, remeshed, retransported."""
    totals = st.totals.add(iterations=inc.iterations, cross_slips=inc.cross_slips,
                           substeps=int(substep))
    st = replace(st, x=inc.x, xi=inc.xi, normals=inc.normals, velocity=(inc.x - st.x) / h,
                 totals=totals)
    return retransport(model, absorb(model, remesh_lines(model, st)))


def _too_many_cuts(state: State, tr, h: float, dt: float) -> NumericalError:
    return NumericalError(
        f"step {state.step + 1} at t = {state.t:.6g}: the displacement stays above "
        f"transport.max_step = {tr.max_step:g} max_spacing, or a line element turns "
        f"by more than transport.max_turn = {tr.max_turn:g} degrees (or reverses), "
        f"after {MAX_CUTS} cuts of dt (to {h / dt:.2g} of it); reduce time.dt")


def _advance(model: Model, state: State, dt: float) -> State:
    """Cover dt by accepted increments, cutting the increment where it is too big or the
    minimiser fails (docs/theory.md §6.8)."""
    tr = model.case.transport
    st = state
    if st.x.shape[0] == 0:
        return st  # every line has collapsed and been removed: nothing is left to move
    done = 0.0
    h = dt
    cuts = 0
    substeps = 0
    failure = None
    while done < dt * (1 - 1e-12):
        h = min(h, dt - done)
        try:
            out = increment(model, st, h)
        except NumericalError as exc:
            # the incremental functional is convex only for dt below 1/|lambda| of its most
            # unstable mode (a supercritical loop or source is physically unstable): where the
            # minimiser fails, the step is cut like one that moves too far
            failure, out = exc, None
        if not isinstance(out, Increment):
            cuts += 1
            if cuts > MAX_CUTS:
                raise failure if failure is not None else _too_many_cuts(state, tr, h, dt)
            # the displacement and the turn are about proportional to the step: cut it to a
            # little less than what fits (at least by 0.8, at most by 0.1)
            h *= 0.5 if out is None else min(0.8, max(0.1, 0.8 / out))
            continue
        failure = None
        cuts = 0
        substep = done + h < dt * (1 - 1e-12)
        substeps += 1
        if substeps > MAX_SUBSTEPS:
            raise NumericalError(
                f"step {state.step + 1} at t = {state.t:.6g}: dt = {dt:g} needs more than "
                f"{MAX_SUBSTEPS} substeps (of {h:.3g} at the last) to keep the displacement "
                f"below transport.max_step = {tr.max_step:g} max_spacing and the turn below "
                f"transport.max_turn; reduce time.dt")
        done += h
        st = _accept(model, st, out, h, substep)
        # what cut the step is often gone after one substep (a bridge across a cusp that
        # opens, merged into the lines by the remeshing): the next substep may be larger
        # again, or the rest of dt goes in substeps of the smallest size (measured: 520
        # substeps of 0.0077 for one step of 4 after a line-free pinch-off, minutes)
        h = 2.0 * h
    return st


def _record(model: Model, state: State, st: State, dt: float) -> State:
    """The state at t + dt with its energies, appended to the energy history."""
    e, ec, w = configuration_energy(model, st.x, st.b, st.xi, st.interacting)
    t, n = state.t + dt, state.step + 1
    record = EnergyRecord(n, t, e + ec, e, e + ec - w)
    return replace(st, t=t, step=n, elastic=e, core=ec, work=w,
                   energy_history=st.energy_history + (record,))


@small_on_one_thread
def step(model: Model, state: State, dt: float) -> State:
    """Advance by dt: incremental minimisation (cut into substeps where the displacement would
    exceed transport.max_step or a line element turn by more than transport.max_turn),
    push-forward, remeshing, new stencil; then the energies (docs/theory.md §6.3, §6.8).

    Below ``core.threads.SERIAL_BELOW`` monopoles the step runs on one numba thread, called
    from Python as through ``monge run``: between its kernel launches L-BFGS runs in Python,
    and a parallel launch after it waits for the sleeping threads."""
    return _record(model, state, _advance(model, state, dt), dt)
