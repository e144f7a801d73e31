"""The constitutive update of the points through the material interface, and the artificial
viscosity (docs/theory.md §5.6–5.9, §5.8).

Each body's material is called once per step for all its points, ``stress, state' =
material.update(state, kinematics, heating)`` (:mod:`monge.materials.base`), with F, ΔF and the
densities the material sees (:mod:`monge.solvers.flow.averaging`).
"""

from __future__ import annotations

import numpy as np

from monge.core.arrays import pad_tensors
from monge.core.transport import compose
from monge.materials.base import Kinematics
from monge.materials.viscosity import artificial_viscosity
from monge.solvers.flow.state import Model, State


def sound_speed(model: Model, state: State) -> np.ndarray:
    """The sound speed c_p of each point's material state."""
    c = np.empty(state.points.shape[0])
    for body, ps, st in zip(model.case.bodies, model.point_slices, state.materials, strict=True):
        c[ps] = body.material.sound_speed(st)
    return c


def viscous_heating(state: State, rho: np.ndarray, rho_old: np.ndarray) -> np.ndarray:
    """The heat per unit mass of the artificial viscosity in this step: the work the viscous
    pressure did in this step's forces, −q_n Δ(1/ρ) (q_n is the one in σ_n, computed from the
    last step's compression rate; docs/theory.md §5.8). Energy is then conserved exactly by the
    AV, even where the volume of a point oscillates from step to step (the new q with the
    present Δv would heat a point at every compression and never pay back)."""
    return -state.q * (1.0 / rho - 1.0 / rho_old)


def update_materials(model: Model, state: State, dF: np.ndarray, rho: np.ndarray,
                     rho_old: np.ndarray, heating: np.ndarray, dt: float
                     ) -> tuple[np.ndarray, np.ndarray, list]:
    """(F_{n+1} = ΔF F_n, σ_{n+1} without the artificial viscosity, the bodies' new material
    states): each body's material called with its points' kinematics (ΔF the increment the
    material sees, 3 × 3: uniaxial and plane strain in 1D and 2D; docs/theory.md §5.6)."""
    dF3 = pad_tensors(dF)
    if dF.shape[1] == 1:
        # Uniaxial: ΔF = diag(ΔF₁₁, 1, 1) scales the first row of F and keeps the others,
        # which is what the product computes (its other terms are exact zeros), without the
        # stacked 3 × 3 matmul (a BLAS call per point: ~0.2 µs each).
        F = state.F.copy()
        F[:, 0, :] *= dF[:, 0, 0, None]
    else:
        F = compose(dF3, state.F)
    stress = np.empty_like(state.stress)
    mats = []
    for body, ps, st in zip(model.case.bodies, model.point_slices, state.materials, strict=True):
        kb = Kinematics(F[ps], dF3[ps], rho[ps], rho_old[ps], dt)
        s, st_new = body.material.update(st, kb, heating[ps])
        stress[ps] = s
        mats.append(st_new)
    return F, stress, mats


def viscous_pressure(model: Model, theta: np.ndarray, dt: float, rho: np.ndarray,
                     rho_old: np.ndarray, c: np.ndarray, ell: np.ndarray,
                     eroded: np.ndarray | None) -> np.ndarray:
    """The artificial viscous pressure q for the next step (von Neumann & Richtmyer 1950;
    Wilkins 1980, eq. (2); docs/theory.md eq. (5.4)), from tr D = ln θ/Δt, exact for the
    (averaged) volume change θ of the step, at the mid-step density and the new lengths ℓ;
    zero on debris, which carries no stress at all."""
    div_v = np.log(theta) / dt
    av = model.case.artificial_viscosity
    q = artificial_viscosity(div_v, 0.5 * (rho + rho_old), c, ell, av.linear, av.quadratic)
    if eroded is not None:
        q[eroded] = 0.0
    return q


def add_viscous_pressure(stress: np.ndarray, q: np.ndarray) -> np.ndarray:
    """σ − q I, in place: the forces use the stress with the viscous pressure."""
    for i in range(3):
        stress[:, i, i] -= q
    return stress
