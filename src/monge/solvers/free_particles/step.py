"""Walking the levels of the precomputed path: one driver step per time level."""

from __future__ import annotations

import math
from dataclasses import replace

from monge.core.threads import small_on_one_thread
from monge.errors import NumericalError
from monge.solvers.free_particles.state import Model, State


def stable_dt(model: Model, state: State) -> float:
    """The level spacing T/steps: one driver step per time level."""
    return model.dt


@small_on_one_thread
def step(model: Model, state: State, dt: float) -> State:
    """Advance to the next time level of the precomputed path."""
    k = state.step + 1
    if k >= model.times.shape[0] or not math.isclose(dt, model.dt, rel_tol=1e-9):
        raise NumericalError(f"free-particles steps by the level spacing {model.dt:.6g}, "
                             f"asked for {dt:.6g} at level {state.step}")
    return replace(state, t=float(model.times[k]), step=k, points=model.paths[k])
