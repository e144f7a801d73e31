r"""The time step: the nodes follow the flow, the current is pushed forward by the map, and
stretched closed lines are re-spaced.

docs/theory.md §1.5 (the push-forward of a line current, x <- phi(x), xi <- grad phi xi, the
flux b unchanged), §6.4 (the line stencil) and §6.9 (re-spacing).  One step of size dt

1. moves every node (every monopole) along its trajectory, x_c' = x_c + u_c
   (:func:`~monge.solvers.field_lines.motion.trajectories`, ``[time] scheme``), and integrates
   ln J along it;
2. pushes the line elements forward by the gradient of the map phi(x) = x + sum_c u_c N_c(x)
   built on the line stencil of the configuration at t (:func:`monge.core.lines.push_forward`),
   xi_a' = xi_a + sum_c W_ac u_c, and the tube volumes by V_a' = J V_a;
3. re-spaces the closed lines that have stretched (:func:`monge.core.lines.respace`: evenly
   spaced monopoles on the curve through them, sum_a xi_a of each line unchanged, the flux
   copied), keeping each new monopole's tube cross-section V/|xi|;
4. builds the stencils of the new configuration.

Positions are the nodes' own (not phi_h(x_a), which differs from x_a + u_a by the smoothing of
the LME interpolant, O(h^2)): the map is known exactly at its nodes.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from monge.core.lines import push_forward, respace
from monge.core.threads import small_on_one_thread
from monge.errors import NumericalError
from monge.solvers.field_lines.model import Frame, Model, State
from monge.solvers.field_lines.motion import trajectories
from monge.solvers.field_lines.transport import stencils

__all__ = ["respace_lines", "step"]


def _push(state: State, u: np.ndarray) -> np.ndarray:
    xi = np.empty_like(state.xi)
    for idx, st in state.stencils:
        _, xi[idx] = push_forward(st, state.x[idx], state.xi[idx], u[idx])
    return xi


def _check(state: State, xi: np.ndarray, x: np.ndarray, dt: float) -> None:
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(xi))):
        raise NumericalError(f"step {state.step + 1} at t = {state.t:.6g}: non-finite position "
                             "or line element (is the velocity finite along the lines?)")
    turned = np.einsum("ai,ai->a", xi, state.xi) <= 0
    if np.any(turned):
        a = int(np.flatnonzero(turned)[0])
        raise NumericalError(f"step {state.step + 1} at t = {state.t:.6g}: the line element of "
                             f"monopole {a} turned by more than 90 degrees in one step; reduce "
                             f"time.dt (now {dt:.3g}) or time.cfl")


def respace_lines(model: Model, x, b, xi, volume, line, tracked, origin, xi0):
    """Re-space the closed lines that have stretched (docs/theory.md §6.9); the open lines are
    left as they are (:func:`monge.core.lines.respace` re-spaces closed cycles only).  Returns
    the new arrays and the number of lines re-spaced; a re-spaced line's monopoles are no
    longer tracked (their material origin is not known)."""
    closed = model.closed[line]
    idx = np.flatnonzero(closed)
    if not (model.case.transport.respace and idx.size):
        return x, b, xi, volume, line, tracked, origin, xi0, 0
    area = volume[idx] / np.linalg.norm(xi[idx], axis=1)
    # respace marks new monopoles "node" = False: that is the mask of the monopoles kept
    arrays = {"line": line[idx], "area": area, "node": np.ones(idx.size, bool),
              "origin": origin[idx], "xi0": xi0[idx], "tracked": tracked[idx]}
    xc, bc, xic, arr, count = respace(x[idx], b[idx], xi[idx], arrays,
                                      max_spacing=model.max_spacing,
                                      target=model.target_spacing)
    if count == 0:
        return x, b, xi, volume, line, tracked, origin, xi0, 0
    fresh_lines = np.unique(arr["line"][~arr["node"]])
    trk = arr["tracked"] & ~np.isin(arr["line"], fresh_lines)
    op = np.flatnonzero(~closed)
    vol_c = arr["area"] * np.linalg.norm(xic, axis=1)
    cat = lambda c, o: np.concatenate([c, o[op]])  # noqa: E731
    return (cat(xc, x), cat(bc, b), cat(xic, xi), cat(vol_c, volume), cat(arr["line"], line),
            cat(trk, tracked), cat(arr["origin"], origin), cat(arr["xi0"], xi0), count)


@small_on_one_thread
def step(model: Model, state: State, dt: float) -> State:
    """Advance by dt: trajectories of the nodes, push-forward of the line elements and tube
    volumes, re-spacing of stretched closed lines, the new stencils."""
    case = model.case
    u, dlnj = trajectories(case.velocity, state.x, state.t, dt, case.time.scheme)
    xi = _push(state, u)
    x = state.x + u
    _check(state, xi, x, dt)
    volume = state.volume * np.exp(dlnj)
    x, b, xi, volume, line, tracked, origin, xi0, count = respace_lines(
        model, x, state.b, xi, volume, state.line, state.tracked, state.origin, state.xi0)
    t = state.t + dt
    frames = state.frames
    # the plot's frames: the first step that reaches each frame time
    due = any(state.t < ft - 1e-9 * ft <= t for ft in model.frame_times)
    if due:
        frames = frames + (Frame(t, x.copy(), xi.copy(), line.copy()),)
    return replace(state, t=t, step=state.step + 1, x=x, b=b, xi=xi, volume=volume, line=line,
                   tracked=tracked, origin=origin, xi0=xi0,
                   stencils=stencils(model, x, b, xi, line), respaced=state.respaced + count,
                   frames=frames)
