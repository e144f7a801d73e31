"""The material interface: kinematics and state in, Cauchy stress and new state out.

Every material of every solver (fluids here, solids in :mod:`monge.materials.solids`) is called
the same way by the explicit OTM integrator (docs/theory.md §5.6), once per step, for all material
points at once::

    stress, new_state = material.update(state, kinematics, heating)

* ``state`` is a dict of flat arrays, one entry per material point (``P`` rows). It always
  holds ``"energy"`` (specific internal energy, J/kg) and ``"pressure"`` (Pa, positive in
  compression); a material adds its own internal variables (plastic strain, temperature, …).
  ``update`` never modifies it in place: it returns a new dict.
* ``kinematics`` is a :class:`Kinematics`: the deformation gradient at the end of the step, its
  increment over the step, densities, volumes and Δt. Tensors are always 3 × 3 (1D and 2D runs
  are embedded in 3D as uniaxial strain and plane strain), so one material serves every ``dim``.
* ``heating`` is the specific energy (J/kg) dissipated into the point this step by stresses
  the solver adds on top of the material's (the artificial viscosity); the material adds it to
  its internal energy.
* ``stress`` is the Cauchy stress at the end of the step, (P, 3, 3), tension positive.

``sound_speed(state)`` gives the current (longitudinal) wave speed per point, for the CFL time
step and the artificial viscosity. ``fields(state)`` names the point data written to snapshots.
Materials are frozen dataclasses of their parameters: pure functions of their inputs.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numba as nb
import numpy as np

from monge.core.transport import adjugate3

State = dict[str, np.ndarray]


@dataclass(frozen=True)
class Kinematics:
    """Motion of the material points over one step, n → n+1 (all tensors (P, 3, 3))."""

    F: np.ndarray  # deformation gradient at n+1 (from the initial configuration)
    dF: np.ndarray  # increment ΔF = ∇φ_{n→n+1}, F_{n+1} = ΔF F_n
    density: np.ndarray  # ρ_{n+1} (P,)
    density_old: np.ndarray  # ρ_n (P,)
    dt: float

    @property
    def J(self) -> np.ndarray:
        """det F_{n+1} = ρ_0 / ρ_{n+1}."""
        return np.linalg.det(self.F)

    def velocity_gradient(self) -> np.ndarray:
        """The mid-step velocity gradient L = (ΔF − I) ΔF_{½}⁻¹ / Δt, ΔF_{½} = ½(I + ΔF):
        second-order accurate at the midpoint configuration, exact for a steady affine flow's
        rate of deformation to O(Δt²)."""
        out = np.empty(self.dF.shape)
        _midpoint_rate(np.ascontiguousarray(self.dF, dtype=np.float64), float(self.dt), out)
        return out

    def rate_of_deformation(self) -> np.ndarray:
        """D = sym L at the midpoint."""
        L = self.velocity_gradient()
        return 0.5 * (L + L.transpose(0, 2, 1))


@nb.njit(parallel=True, cache=True)
def _midpoint_rate(dF, dt, out):  # pragma: no cover - compiled
    """L = (ΔF − I) H⁻¹ / Δt with H = ½(I + ΔF), H⁻¹ by its adjugate, point by point (numpy's
    stacked solve calls LAPACK once per point: 50 ms at 1e5 points). H is near the identity
    for any step the CFL condition admits, so the adjugate is as accurate as a pivoted LU."""
    for p in nb.prange(dF.shape[0]):
        h00 = 0.5 * (1.0 + dF[p, 0, 0])
        h11 = 0.5 * (1.0 + dF[p, 1, 1])
        h22 = 0.5 * (1.0 + dF[p, 2, 2])
        h01 = 0.5 * dF[p, 0, 1]
        h02 = 0.5 * dF[p, 0, 2]
        h10 = 0.5 * dF[p, 1, 0]
        h12 = 0.5 * dF[p, 1, 2]
        h20 = 0.5 * dF[p, 2, 0]
        h21 = 0.5 * dF[p, 2, 1]
        a00, a01, a02, a10, a11, a12, a20, a21, a22 = adjugate3(h00, h01, h02, h10, h11, h12,
                                                                h20, h21, h22)
        r = 1.0 / ((h00 * a00 + h01 * a10 + h02 * a20) * dt)
        for i in range(3):
            g0 = dF[p, i, 0] - (1.0 if i == 0 else 0.0)
            g1 = dF[p, i, 1] - (1.0 if i == 1 else 0.0)
            g2 = dF[p, i, 2] - (1.0 if i == 2 else 0.0)
            out[p, i, 0] = (g0 * a00 + g1 * a10 + g2 * a20) * r
            out[p, i, 1] = (g0 * a01 + g1 * a11 + g2 * a21) * r
            out[p, i, 2] = (g0 * a02 + g1 * a12 + g2 * a22) * r


class Material(Protocol):
    """What the integrator needs of a material (see the module docstring)."""

    def init_state(self, density: np.ndarray, energy: np.ndarray | None = None,
                   pressure: np.ndarray | None = None) -> State:
        """The state at t = 0 from the initial density and, if given, energy or pressure."""
        ...

    def update(self, state: State, kin: Kinematics, heating: np.ndarray
               ) -> tuple[np.ndarray, State]:
        """Cauchy stress (P, 3, 3) at n+1 and the new state."""
        ...

    def sound_speed(self, state: State) -> np.ndarray:
        ...

    def stress(self, state: State) -> np.ndarray:
        """The Cauchy stress of a state (at t = 0, before any update)."""
        ...


def isotropic(p: np.ndarray) -> np.ndarray:
    """−p I as (P, 3, 3)."""
    s = np.zeros((p.shape[0], 3, 3))
    for i in range(3):
        s[:, i, i] = -p
    return s
