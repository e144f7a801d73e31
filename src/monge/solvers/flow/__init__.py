"""OTM explicit dynamics of fluids (and, through the same material interface, solids).

    ∂ρ/∂t + ∇·(ρv) = 0,   ρ Dv/Dt = ∇·σ + ρg,   ρ De/Dt = σ : D        (docs/theory.md §5.1)

Li, Habbal & Ortiz, IJNME 83 (2010) 1541; docs/theory.md §5 and docs/flow.md. The solver hooks
(:class:`monge.solvers.base.Solver`) are implemented in the modules of this package:

- :mod:`.state`: the frozen :class:`~.state.Model`, the :class:`~.state.State` and its energy
  :class:`~.state.Ledger`;
- :mod:`.discretise`: :func:`init`, the bodies' nodes and points and the first supports;
- :mod:`.scheme`: :func:`step`, the sequence of sub-steps, each in its own module —
  :mod:`.forces`, :mod:`.transfer` (point ↔ node velocity, kick), :mod:`.walls`,
  :mod:`.contact`, :mod:`.averaging` (F-bar), :mod:`.volume` (the volume of a closed box,
  pinned), :mod:`.constitutive` (materials, artificial viscosity), :mod:`.fracture`
  (eigenerosion), :mod:`.stabilisation`, :mod:`.supports` (reconnection);
- :mod:`.timestep`: :func:`stable_dt`;
- :mod:`.energy` and :mod:`.fields`: the energies and what a run reports
  (:func:`point_fields`, :func:`node_fields`, :func:`diagnostics`, :func:`summary_fields`,
  :func:`checkpoint_arrays`);
- :mod:`.restart`: :func:`restore`, the state of a checkpoint, for a bitwise restart.

Walls of the container (``[domain] walls = true``) are rigid, frictionless and unilateral.
Bodies (``[[bodies]]``) keep their own nodes: the points of a body see only its nodes.
"""

from monge.core.threads import small_on_one_thread
from monge.solvers.flow import discretise as _discretise
from monge.solvers.flow import energy as _energy
from monge.solvers.flow import fields as _fields
from monge.solvers.flow import membrane_only as _mo
from monge.solvers.flow import restart as _restart
from monge.solvers.flow import scheme as _scheme
from monge.solvers.flow import timestep as _timestep

# A case whose bodies are all membranes (no OTM body) runs on the membrane hooks
# (:mod:`.membrane_only`); the others on the OTM ones.


def _only(model) -> bool:
    return isinstance(model, _mo.MembraneModel)


def init(case, consume_states: bool = False):
    """Discretise the case: the OTM bodies (:func:`.discretise.init`), or the membranes alone."""
    if not case.bodies:
        return _mo.init(case, consume_states)
    model, state = _discretise.init(case, consume_states)
    if case.membranes:
        model, state = _with_membranes(case, model, state)
    return model, state


def _with_membranes(case, model, state):
    """The membranes of a case with OTM bodies (a fluid inside a balloon): built, and each
    checked to enclose the body it names (``bodies.N.encloses``, CaseError)."""
    from dataclasses import replace

    from monge.solvers.flow import membranes as mb
    from monge.solvers.flow.membrane.spec import check_encloses

    bodies = mb.build(case)
    names = [b.name for b in case.bodies]
    for b in bodies:
        if b.spec.encloses is not None:
            ps = model.point_slices[names.index(b.spec.encloses)]
            check_encloses(b.model.mesh, state.points[ps], f"{b.key}.encloses",
                           f"the body {b.spec.encloses!r}")
    model = replace(model, membranes=bodies)
    return model, replace(state, sheets=mb.initial(case, model.container, bodies))


@small_on_one_thread
def step(model, state, dt: float):
    return _mo.step(model, state, dt) if _only(model) else _scheme.step(model, state, dt)


def stable_dt(model, state) -> float:
    return _mo.stable_dt(model, state) if _only(model) else _timestep.stable_dt(model, state)


def energies(model, state) -> dict:
    return _mo.diagnostics(model, state) if _only(model) else _energy.energies(model, state)


def point_fields(model, state) -> dict:
    return _mo.point_fields(model, state) if _only(model) else _fields.point_fields(model, state)


def point_cells(model, state):
    """The snapshots' cells: a membranes-only case's triangles (or segments) with their data;
    (None, None) otherwise (vertex cells)."""
    return _mo.point_cells(model, state) if _only(model) else (None, None)


def surfaces(model, state) -> dict:
    """The surfaces written besides the points: the membranes around an OTM fluid, as
    ``membranes`` (:func:`.membranes.surface`); none otherwise (a membranes-only case's
    points are the membranes already, :func:`point_cells`)."""
    if _only(model) or not model.membranes:
        return {}
    from monge.solvers.flow import membranes as mb

    return {"membranes": mb.surface(model.membranes, state.sheets, model.dim)}


def node_fields(model, state) -> dict:
    return _mo.node_fields(model, state) if _only(model) else _fields.node_fields(model, state)


def diagnostics(model, state) -> dict:
    return _mo.diagnostics(model, state) if _only(model) else _fields.diagnostics(model, state)


def summary_fields(model, state, history: list) -> dict:
    return (_mo.summary_fields(model, state, history) if _only(model)
            else _fields.summary_fields(model, state, history))


def checkpoint_arrays(model, state) -> tuple[dict, dict]:
    return (_mo.checkpoint_arrays(model, state) if _only(model)
            else _fields.checkpoint_arrays(model, state))


def restore(model, arrays: dict, attrs: dict):
    return (_mo.restore(model, arrays, attrs) if _only(model)
            else _restart.restore(model, arrays, attrs))


__all__ = [
    "checkpoint_arrays",
    "diagnostics",
    "energies",
    "init",
    "node_fields",
    "point_cells",
    "point_fields",
    "restore",
    "stable_dt",
    "step",
    "summary_fields",
    "surfaces",
]
