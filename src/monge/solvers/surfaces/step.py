"""The time step: incremental minimisation, push-forward, re-spacing, a new transport map.

docs/theory.md §1.7 (the incremental principle, eq. 1.5), §1.5 (the push-forward), §7.2–7.3.
A step of size dt is covered by accepted increments; each one

1. minimises the incremental functional over the nodes' degrees of freedom
   (:func:`~monge.solvers.surfaces.kinetics.minimise_step`),
2. pushes the particles forward through the map (:func:`~monge.solvers.surfaces.transport.
   push_forward`: x <- phi(x), xi <- F xi or a <- cof(F) a) and moves the nodes by u,
3. re-spaces the boundaries and removes vanished grains (:mod:`~monge.solvers.surfaces.remesh`,
   :mod:`~monge.solvers.surfaces.network`),
4. builds the operator of the new configuration.

An increment whose largest nodal displacement exceeds a quarter of the smallest element (a
boundary that would fold over itself in one step), that would halve or double an element, or
on which Newton's method fails (an element the minimiser would shrink to zero, where the
functional is not smooth) is cut in half, up to :data:`MAX_CUTS` times; the minimisation
itself needs no stability limit (the functional is convex).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from monge.core.threads import small_on_one_thread
from monge.errors import NumericalError
from monge.solvers.surfaces import network as net
from monge.solvers.surfaces.kinetics import minimise_step
from monge.solvers.surfaces.model import Model, State
from monge.solvers.surfaces.remesh import remesh_curves
from monge.solvers.surfaces.tension import Tension
from monge.solvers.surfaces.transport import (
    curve_operator,
    nodal_displacement,
    push_forward,
    surface_operator,
)

__all__ = ["MAX_CUTS", "build_operator", "energy", "measure", "step", "tension"]

MAX_CUTS = 12


def tension(model: Model) -> Tension:
    """The case's tension gamma(n) (:mod:`~monge.solvers.surfaces.tension`)."""
    m = model.case.material
    return Tension(m.tension, m.anisotropy, m.symmetry, np.radians(m.angle))


def energy(model: Model, a: np.ndarray) -> float:
    """E = sum_p gamma(n_p) |a_p| (surface or line tension, docs/theory.md §7.3)."""
    return tension(model).energy(a) if a.shape[0] else 0.0


def measure(model: Model, st: State) -> float:
    """Total length (dim 2) or area (dim 3) of the boundaries: sum_p |a_p|."""
    return float(np.linalg.norm(st.a, axis=1).sum())


def build_operator(model: Model, st: State):
    """The transport operator of the state's configuration (one per mode)."""
    tr = model.case.transport
    if model.mode == "curves":
        return curve_operator(st.x, st.a, st.label, tr)
    if model.mode == "surface":
        return surface_operator(st.x, st.a, st.X, st.conn, tr)
    return net.operator(st, model.box)


def _closure(a: np.ndarray, a1: np.ndarray) -> np.ndarray:
    """The least change (in sum |da_p|^2/|a_p|) that restores sum_p a_p to its value before the
    push-forward: the tangent-plane LME map conserves it only up to its quadrature error
    (docs/theory.md §7.2, the closure correction that the column conditions of §6.4 give lines
    is not yet designed for surfaces); P1 maps need none (their defect is round-off)."""
    w = np.linalg.norm(a1, axis=1)
    return a1 - np.outer(w / w.sum(), a1.sum(axis=0) - a.sum(axis=0))


def _increment(model: Model, st: State, dt: float):
    """The moved state of one increment, or None when its displacement is too large."""
    case = model.case
    try:
        s, info = minimise_step(st.op, st.a, tension(model), case.material.mobility,
                                dt, case.solver.rtol, case.solver.max_iter)
    except NumericalError:
        # an element that the minimiser would shrink to zero in this increment (a short
        # segment next to a fast junction) makes the functional non-smooth at its minimum:
        # the increment is cut, and the topology is changed before the element vanishes
        return None
    u = nodal_displacement(st.op, s)
    smallest = float(np.linalg.norm(st.a, axis=1).min())
    if model.mode == "surface":
        smallest = np.sqrt(smallest)
    if float(np.abs(u).max(initial=0.0)) > 0.25 * smallest:
        return None
    x1, a1 = push_forward(st.op, st.x, st.a, u)
    ratio = np.linalg.norm(a1, axis=1) / np.linalg.norm(st.a, axis=1)
    if ratio.size and (ratio.min() < 0.5 or ratio.max() > 2.0):
        return None  # an element that would halve or double in one increment: cut it
    if model.mode == "surface" and case.transport.shape == "lme":
        a1 = _closure(st.a, a1)
    if not (np.all(np.isfinite(x1)) and np.all(np.isfinite(a1))):
        raise NumericalError(f"non-finite positions or elements at step {st.step + 1}")
    X1 = x1 if model.mode == "curves" else st.X + u
    v = (x1 - st.x) / dt
    vn = u / dt
    moved = replace(st, x=x1, a=a1, X=X1, velocity=v, node_velocity=vn,
                    totals=st.totals.add(newton_iterations=info.iterations))
    return moved


def _remesh(model: Model, st: State, t: float) -> State:
    tr = model.case.transport
    if model.mode == "curves":
        x, xi, label, respaced, removed = remesh_curves(st.x, st.a, st.label, model.spacing, tr)
        if respaced == removed == 0:
            return st
        totals = st.totals.add(respaced=respaced, collapsed=removed)
        if removed and totals.first_event_time < 0:
            totals = replace(totals, first_event_time=t)
        P = x.shape[0]
        return replace(st, x=x, a=xi, label=label, X=x, junction=np.zeros(P, bool),
                       velocity=np.zeros((P, 3)),
                       node_velocity=np.zeros((P, 3)), totals=totals)
    if model.mode == "network":
        return net.remesh(model, st, t)
    return st


@small_on_one_thread
def step(model: Model, state: State, dt: float) -> State:
    """Advance by dt (module docstring); the energy after the step is recorded."""
    if state.x.shape[0] == 0:  # every grain has vanished
        return replace(state, t=state.t + dt, step=state.step + 1)
    st = state
    done, h, cuts = 0.0, dt, 0
    while done < dt * (1 - 1e-12):
        h = min(h, dt - done)
        moved = _increment(model, st, h)
        if moved is None:
            cuts += 1
            if cuts > MAX_CUTS:
                raise NumericalError(f"step {state.step + 1} at t = {state.t:.6g}: a node moves "
                                     "more than a quarter of the smallest element even after "
                                     f"{MAX_CUTS} cuts of time.dt; reduce time.dt")
            h *= 0.5
            continue
        done += h
        if done < dt * (1 - 1e-12):
            moved = replace(moved, totals=moved.totals.add(substeps=1))
        st = _remesh(model, moved, state.t + done)
        if st.x.shape[0] == 0:
            break
        st = replace(st, op=build_operator(model, st))
    e = energy(model, st.a)
    t = state.t + dt
    frames = st.frames
    case = model.case
    every = max(1, round(case.time.end / case.time.dt / 5))
    if case.dim == 2 and (state.step + 1) % every == 0:
        frames = frames + ((t, st.x, st.a),)
    return replace(st, t=t, step=state.step + 1, energy=e, frames=frames,
                   history=st.history + ((t, e, measure(model, st)),))
