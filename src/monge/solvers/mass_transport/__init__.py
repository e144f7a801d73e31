"""Mass transport by incremental transport maps: diffusion, advection–diffusion, Fokker–Planck.

    ∂ρ/∂t + ∇·(ρc) = κΔρ in Ω, no flux on ∂Ω      (docs/theory.md §3.1; Fokker–Planck: c = −∇V)

One explicit OTM step (docs/theory.md §3.4–3.5, from the particle discretisation of the weak form
of the JKO step with ∇φ⁻¹ ≈ I; Li, Habbal & Ortiz, IJNME 83 (2010) 1541; Jordan, Kinderlehrer &
Otto, SIAM J. Math. Anal. 29 (1998) 1):

1. lumped nodal mass m_a = Σ_p w_p N_a(x_p) (or the consistent matrix M_ab = Σ_p w_p N_a N_b);
2. nodal velocity v_a = M⁻¹ κ Σ_p V_p (ρ_p − ρ̂_a) ∇N_a(x_p) + c(x̃_a, t + Δt/2): the entropic
   force of the JKO weak form, plus the given advection field at the nodes, at the explicit
   midpoint x̃_a = x_a + ½Δt c(x_a, t) (second order in Δt, exact in space for affine c);
3. nodal update x_a ← x_a + Δt v_a, wall nodes sliding along the wall (no flux);
4. material points by push-forward: x_p ← φ(x_p), V_p ← det ∇φ(x_p) V_p, ρ_p = m_p/V_p;
5. nodal spacing h_a follows the nodal volume Σ_p N_a V_p (so supports stretch with the flow),
   then reconnection: range search and new LME shape functions (Arroyo & Ortiz, IJNME 65
   (2006) 2167).

Weights: w_p = m_p + ε ρ̄ V⁰_p with the mass floor ε (``discretization.mass_floor``, ρ̄ the mean
density, V⁰_p the initial volume): a hidden uniform background that is transported and diffuses
with the physical mass (a constant is itself a solution of the heat equation) but is not part of
the output density m_p/V_p. It leaves the scheme unchanged wherever ρ ≫ ερ̄; in near-vacuum it
replaces the unbounded diffusion velocity −κ∇log ρ of a Gaussian tail, which otherwise drives
nodes through walls (docs/theory.md §3.5, "Mass floor"), by a bounded one. The relative L1 error
it adds is of order ε.

Mass is exact: m_p never changes. Density stays positive while det ∇φ > 0, which is checked.

With ``[time] scheme = "implicit"`` step 2–3 is replaced by the minimisation of the discrete JKO
functional over the nodal displacements (docs/theory.md §3.6), which is not limited by
Δt ≲ h²/κ; steps 4–5 are the same.

Modules: :mod:`.state` (the frozen model and the state), :mod:`.discretise` (``init``),
:mod:`.explicit` (steps 1–3), :mod:`.jko_functional` and :mod:`.implicit` (the implicit step),
:mod:`.push_forward` (steps 4–5), :mod:`.step`, :mod:`.timestep` and :mod:`.fields` (what a state
reports), :mod:`.restart` (the checkpoint, and the bitwise restart from it), :mod:`.manifold`
(mass on a 2-manifold in 3D: ``[domain] shape = "sphere-surface"``, the same step with
tangent-plane shape functions and surface gradients). Below are the solver hooks
(:class:`monge.solvers.base.Solver`), which send a surface case to :mod:`.manifold`.
"""

from typing import Any

from monge.core.threads import small_on_one_thread
from monge.solvers.mass_transport import discretise as _discretise
from monge.solvers.mass_transport import fields as _fields
from monge.solvers.mass_transport import manifold as _manifold
from monge.solvers.mass_transport import restart as _restart
from monge.solvers.mass_transport import step as _step
from monge.solvers.mass_transport import timestep as _timestep

# A case on a surface ([domain] shape = "sphere-surface") is solved by :mod:`.manifold`; each
# hook below sends its model there, and every other case to the volume modules.


def _on_surface(model: Any) -> bool:
    return isinstance(model, _manifold.SurfaceModel)


def init(case: Any, consume_states: bool = False) -> tuple[Any, Any]:
    if getattr(case, "on_surface", False):
        return _manifold.init(case, consume_states)
    return _discretise.init(case, consume_states)


@small_on_one_thread
def step(model: Any, state: Any, dt: float) -> Any:
    return (_manifold.step if _on_surface(model) else _step.step)(model, state, dt)


def stable_dt(model: Any, state: Any) -> float:
    return (_manifold.stable_dt if _on_surface(model) else _timestep.stable_dt)(model, state)


def point_fields(model: Any, state: Any) -> dict:
    return (_manifold.point_fields if _on_surface(model) else _fields.point_fields)(model, state)


def node_fields(model: Any, state: Any) -> dict:
    return (_manifold.node_fields if _on_surface(model) else _fields.node_fields)(model, state)


def diagnostics(model: Any, state: Any) -> dict:
    return (_manifold.diagnostics if _on_surface(model) else _fields.diagnostics)(model, state)


def checkpoint_arrays(model: Any, state: Any) -> tuple[dict, dict]:
    hook = _manifold.checkpoint_arrays if _on_surface(model) else _restart.checkpoint_arrays
    return hook(model, state)


def restore(model: Any, arrays: dict, attrs: dict) -> Any:
    return (_manifold.restore if _on_surface(model) else _restart.restore)(model, arrays, attrs)


__all__ = [
    "checkpoint_arrays",
    "diagnostics",
    "init",
    "node_fields",
    "point_fields",
    "restore",
    "stable_dt",
    "step",
]
