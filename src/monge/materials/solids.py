"""Solid materials: compressible neo-Hookean elasticity and finite-deformation J2 plasticity.

Both follow the interface of :mod:`monge.materials.base`: the deformation gradient (and its
increment) in, the Cauchy stress and a new state out, and both are objective: a rotation
superposed on the motion rotates the stress and leaves every scalar internal variable unchanged.

**Neo-Hookean** (:class:`NeoHookean`), the compressible form of Simo & Hughes, *Computational
Inelasticity* (Springer 1998), §9.2, with a volumetric energy that grows without bound as J → 0::

    W(F) = μ/2 (Ī₁ − 3) + κ/2 [½(J² − 1) − ln J],   Ī₁ = tr b̄,  b̄ = J^{-2/3} F Fᵀ,
    σ = (μ/J) dev b̄ + (κ/2)(J − 1/J) I.

**J2 plasticity** (:class:`J2Plasticity`) with the multiplicative split F = Fᵉ Fᵖ, the Hencky
(logarithmic) elastic energy and the exponential-map return of Eterovic & Bathe, IJNME 30 (1990)
1099, and Simo, CMAME 99 (1992) 61, which for J2 flow is the variational constitutive update of
Ortiz & Stainier, CMAME 171 (1999) 419 (the incremental energy is minimised over the plastic
increment, and the minimiser is the radial return in logarithmic strain space). One step::

    bᵉ_tr = ΔF bᵉ_n ΔFᵀ = Σ λᵢ² nᵢ⊗nᵢ,   εᵢ = ln λᵢ,   θ = Σ εᵢ = ln J,   eᵢ = εᵢ − θ/3,
    q_tr = 2G √(3/2 Σ eᵢ²),   f = q_tr − σ_y(εᵖ_n, 0, T_n),
    f > 0:  solve  q_tr − 3G Δεᵖ = σ_y(εᵖ_n + Δεᵖ, Δεᵖ/Δt, T_n)   for Δεᵖ (safeguarded Newton),
    eᵢ ← eᵢ (1 − 3G Δεᵖ/q_tr),   bᵉ_{n+1} = Σ exp(2(θ/3 + eᵢ)) nᵢ⊗nᵢ,
    τ = Σ 2G eᵢ nᵢ⊗nᵢ − J p I  (Kirchhoff),   σ = τ/J.

Under proportional loading (fixed principal axes, fixed deviatoric direction) the return is exact,
whatever the step: the uniaxial test checks this to round-off. The volumetric response is either
elastic, τ_vol = K ln J (the Hencky energy K/2 (ln J)²), or an equation of state p(ρ, e) such as
:class:`monge.materials.eos.MieGruneisen` — the deviatoric response then rides on the EOS pressure,
σ = −p I + τ_dev/J, as in every hydrocode since Wilkins (1964).

Hardening laws σ_y(εᵖ, ε̇ᵖ, T): :class:`LinearHardening` σ₀ + H εᵖ, :class:`PowerLawHardening`
σ₀(1 + εᵖ/ε₀)^{1/n}, and :class:`JohnsonCook` (Johnson & Cook, Proc. 7th Int. Symp. Ballistics,
The Hague 1983, 541)::

    σ_y = (A + B εᵖⁿ)(1 + C ln ε̇*)(1 − T*ᵐ),   ε̇* = max(ε̇ᵖ/ε̇₀, 1),
    T* = (T − T_room)/(T_melt − T_room) clipped to [0, 1].

The rate term is implicit (backward Euler in Δεᵖ), so the local problem is a scalar nonlinear
equation; it is solved by Newton's method kept inside the bracket [0, q_tr/3G], where the residual
changes sign, with bisection whenever a Newton step leaves the bracket or does not halve the
residual fast enough (Numerical Recipes' ``rtsafe``) — robust for the infinite slope of εᵖⁿ at
εᵖ = 0 and the kink of the rate term at ε̇ᵖ = ε̇₀. The temperature is explicit in the step.

**Energy.** The specific internal energy is updated with the work the stress does, de = σ:D dt/ρ
(+ the solver's heating). For the deviatoric (and elastic volumetric) part the discrete work is
the work of the exact solution of the step along its proportional path, Δe = [Wᵉ_{n+1} − Wᵉ_n +
∫σ_y dεᵖ]/ρ₀, the integral taken over [εᵖ_n, εᵖ_{n+1}] at the step's rate and temperature. The
stored elastic energy Wᵉ = q²/6G (+ K/2 (ln J)²) is a state function, so an elastic cycle returns
e exactly, and the dissipated energy is exactly the plastic work; both agree with ∫σ:D dt to
second order on any path. With an EOS the volume work is trapezoidal, −½(p_n + p_{n+1}) Δ(1/ρ),
solved implicitly (the EOS is affine in e). Plastic work heats the point adiabatically: ΔT =
(β ∫σ_y dεᵖ/ρ₀ + heating)/c_v, Taylor–Quinney β ≈ 0.9 (Taylor & Quinney, Proc. R. Soc. A 143
(1934) 307).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from monge.core.transport import compose, determinant
from monge.errors import NumericalError
from monge.materials.base import Kinematics, State, isotropic
from monge.materials.eos import MieGruneisen

_EYE9 = np.eye(3).ravel()


def moduli_from_young(youngs_modulus: float, poisson_ratio: float) -> tuple[float, float]:
    """(K, G) from Young's modulus and Poisson's ratio: K = E/3(1 − 2ν), G = E/2(1 + ν)."""
    E, nu = float(youngs_modulus), float(poisson_ratio)
    if not (E > 0 and -1.0 < nu < 0.5):
        raise ValueError(f"need E > 0 and -1 < nu < 0.5, got E={E}, nu={nu}")
    return E / (3.0 * (1.0 - 2.0 * nu)), E / (2.0 * (1.0 + nu))


def _as_points(x, P: int) -> np.ndarray:
    if x is None:
        x = 0.0
    return np.broadcast_to(np.asarray(x, dtype=float), (P,)).copy()


# ------------------------------------------------------------------------------------------------
# Neo-Hookean
# ------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class NeoHookean:
    """Compressible neo-Hookean solid (Simo & Hughes 1998, §9.2; see the module docstring).

    density: reference density ρ₀ (kg/m³); shear_modulus μ and bulk_modulus κ (Pa), the
    small-strain moduli. ``NeoHookean.from_young(ρ₀, E, ν)`` builds it from E and ν.
    State: energy, pressure, strain_energy (W/ρ₀, J/kg), J, density, b (F Fᵀ, flattened (P, 9)).
    """

    density: float
    shear_modulus: float
    bulk_modulus: float

    @classmethod
    def from_young(cls, density: float, youngs_modulus: float, poisson_ratio: float):
        K, G = moduli_from_young(youngs_modulus, poisson_ratio)
        return cls(density=density, shear_modulus=G, bulk_modulus=K)

    def init_state(self, density, energy=None, pressure=None) -> State:
        density = np.asarray(density, dtype=float)
        P = density.shape[0]
        if pressure is not None and np.any(np.asarray(pressure) != 0.0):
            raise ValueError("a neo-Hookean solid starts stress-free at F = I; it cannot be "
                             "given an initial pressure")
        return {"energy": _as_points(0.0 if energy is None else energy, P),
                "pressure": np.zeros(P), "strain_energy": np.zeros(P), "J": np.ones(P),
                "density": density.copy(), "b": np.tile(_EYE9, (P, 1))}

    def _stress_energy(self, b: np.ndarray, J: np.ndarray):
        mu, kappa = self.shear_modulus, self.bulk_modulus
        bbar = b * (J ** (-2.0 / 3.0))[:, None, None]
        i1 = np.trace(bbar, axis1=1, axis2=2)
        p = -0.5 * kappa * (J - 1.0 / J)
        sigma = (mu / J)[:, None, None] * bbar
        for i in range(3):
            sigma[:, i, i] += -(mu / J) * i1 / 3.0 - p
        W = 0.5 * mu * (i1 - 3.0) + 0.5 * kappa * (0.5 * (J ** 2 - 1.0) - np.log(J))
        return sigma, p, W

    def update(self, state: State, kin: Kinematics, heating) -> tuple[np.ndarray, State]:
        F = kin.F
        P = F.shape[0]
        # the core's one-pass kernels: numpy's stacked det and matmul call LAPACK and BLAS once
        # per point (26 and 13 ms at 1e5 points, against 0.2 and 4 ms)
        J = determinant(F)
        if not np.all(J > 0):
            raise NumericalError(f"neo-Hookean: det F <= 0 at {int(np.sum(~(J > 0)))} points")
        b = compose(F, np.ascontiguousarray(F.transpose(0, 2, 1)))
        sigma, p, W = self._stress_energy(b, J)
        w = W / self.density
        energy = state["energy"] + (w - state["strain_energy"]) + _as_points(heating, P)
        new = dict(state)
        new.update(energy=energy, pressure=p, strain_energy=w, J=J,
                   density=np.asarray(kin.density, dtype=float).copy(), b=b.reshape(P, 9))
        return sigma, new

    def stress(self, state: State) -> np.ndarray:
        P = state["J"].shape[0]
        return self._stress_energy(state["b"].reshape(P, 3, 3), state["J"])[0]

    def sound_speed(self, state: State) -> np.ndarray:
        """√((K_t + 4/3 G_t)/ρ): K_t = ρ dp/dρ = κ/2 (J + 1/J) is exact for this W; the shear
        stiffness is estimated as μ max(1, Ī₁/3)/J, which is μ at F = I and grows with the
        stretch as the neo-Hookean incremental moduli do."""
        J, rho = state["J"], state["density"]
        P = J.shape[0]
        i1 = np.trace(state["b"].reshape(P, 3, 3), axis1=1, axis2=2) * J ** (-2.0 / 3.0)
        kt = 0.5 * self.bulk_modulus * (J + 1.0 / J)
        gt = self.shear_modulus * np.maximum(1.0, i1 / 3.0) / J
        return np.sqrt((kt + 4.0 / 3.0 * gt) / rho)

    def fields(self, state: State) -> dict[str, np.ndarray]:
        return {k: state[k] for k in ("pressure", "energy", "J")}


# ------------------------------------------------------------------------------------------------
# Hardening laws
# ------------------------------------------------------------------------------------------------

_LINEAR, _POWER, _JOHNSON_COOK = 0, 1, 2


@dataclass(frozen=True)
class LinearHardening:
    """σ_y = σ₀ + H εᵖ (H the plastic modulus dσ_y/dεᵖ, not the tangent modulus E_t;
    H = E E_t/(E − E_t))."""

    yield_stress: float
    modulus: float = 0.0
    code = _LINEAR

    def params(self) -> np.ndarray:
        return np.array([self.yield_stress, self.modulus], dtype=float)

    def flow_stress(self, eps_p, rate=0.0, temperature=None):
        return self.yield_stress + self.modulus * np.asarray(eps_p, dtype=float)


@dataclass(frozen=True)
class PowerLawHardening:
    """σ_y = σ₀ (1 + εᵖ/ε₀)^{1/n} (the hardening of Camacho & Ortiz, CMAME 142 (1997) 269)."""

    yield_stress: float
    reference_strain: float
    exponent: float
    code = _POWER

    def params(self) -> np.ndarray:
        return np.array([self.yield_stress, self.reference_strain, self.exponent], dtype=float)

    def flow_stress(self, eps_p, rate=0.0, temperature=None):
        base = 1.0 + np.asarray(eps_p, dtype=float) / self.reference_strain
        return self.yield_stress * base ** (1.0 / self.exponent)


@dataclass(frozen=True)
class JohnsonCook:
    """σ_y = (A + B εᵖⁿ)(1 + C ln max(ε̇ᵖ/ε̇₀, 1))(1 − T*ᵐ) (Johnson & Cook 1983; module
    docstring). Temperatures in K; reference_rate ε̇₀ in 1/s (1 s⁻¹ in the 1983 paper)."""

    A: float
    B: float
    n: float
    C: float = 0.0
    m: float = 1.0
    reference_rate: float = 1.0
    room_temperature: float = 294.0
    melt_temperature: float = 1.0e30
    code = _JOHNSON_COOK

    def params(self) -> np.ndarray:
        return np.array([self.A, self.B, self.n, self.C, self.reference_rate, self.m,
                         self.room_temperature, self.melt_temperature], dtype=float)

    def homologous_temperature(self, temperature):
        t = (np.asarray(temperature, dtype=float) - self.room_temperature) / (
            self.melt_temperature - self.room_temperature)
        return np.clip(t, 0.0, 1.0)

    def flow_stress(self, eps_p, rate=0.0, temperature=None):
        eps_p = np.asarray(eps_p, dtype=float)
        strain = self.A + self.B * np.where(eps_p > 0, np.abs(eps_p), 0.0) ** self.n
        ratio = np.maximum(np.asarray(rate, dtype=float) / self.reference_rate, 1.0)
        t = self.homologous_temperature(self.room_temperature if temperature is None
                                        else temperature)
        return strain * (1.0 + self.C * np.log(ratio)) * (1.0 - t ** self.m)


Hardening = LinearHardening | PowerLawHardening | JohnsonCook


# ------------------------------------------------------------------------------------------------
# The per-point kernel
# ------------------------------------------------------------------------------------------------

@nb.njit(cache=True)
def _eigh3(a, w, v):
    """Eigen-decomposition of the symmetric 3 × 3 ``a`` (overwritten) by cyclic Jacobi
    rotations: w the eigenvalues, v the eigenvectors as columns. Jacobi keeps the small
    eigenvalues of bᵉ to full relative accuracy, which the logarithm needs."""
    for i in range(3):
        for j in range(3):
            v[i, j] = 1.0 if i == j else 0.0
    for _sweep in range(50):
        off = a[0, 1] ** 2 + a[0, 2] ** 2 + a[1, 2] ** 2
        diag = a[0, 0] ** 2 + a[1, 1] ** 2 + a[2, 2] ** 2
        if off <= 1e-36 * diag or off == 0.0:
            break
        for pq in range(3):
            p = 0 if pq < 2 else 1
            q = 1 if pq == 0 else 2
            apq = a[p, q]
            if apq == 0.0:
                continue
            theta = (a[q, q] - a[p, p]) / (2.0 * apq)
            if abs(theta) > 1e150:
                t = 0.5 / theta
            else:
                t = (1.0 if theta >= 0 else -1.0) / (abs(theta) + np.sqrt(theta * theta + 1.0))
            c = 1.0 / np.sqrt(t * t + 1.0)
            s = t * c
            for k in range(3):
                akp = a[k, p]
                akq = a[k, q]
                a[k, p] = c * akp - s * akq
                a[k, q] = s * akp + c * akq
            for k in range(3):
                apk = a[p, k]
                aqk = a[q, k]
                a[p, k] = c * apk - s * aqk
                a[q, k] = s * apk + c * aqk
            for k in range(3):
                vkp = v[k, p]
                vkq = v[k, q]
                v[k, p] = c * vkp - s * vkq
                v[k, q] = s * vkp + c * vkq
    for i in range(3):
        w[i] = a[i, i]


@nb.njit(cache=True)
def _flow(code, hp, eps, dgam, dt, temp):
    """σ_y(εᵖ_n + Δεᵖ, Δεᵖ/Δt, T) and its derivative with respect to Δεᵖ."""
    if code == 0:
        return hp[0] + hp[1] * eps, hp[1]
    if code == 1:
        base = 1.0 + eps / hp[1]
        inv_n = 1.0 / hp[2]
        return hp[0] * base ** inv_n, hp[0] * inv_n / hp[1] * base ** (inv_n - 1.0)
    A, B, n, C, rate0, m, t_room, t_melt = hp[0], hp[1], hp[2], hp[3], hp[4], hp[5], hp[6], hp[7]
    # The slope of εᵖⁿ is infinite at 0 for n < 1: evaluate it a hair inside, which only
    # shortens the first Newton step (the bracket does the rest).
    e_safe = eps if eps > 1e-12 else 1e-12
    g = A + B * (eps ** n if eps > 0.0 else 0.0)
    dg = B * n * e_safe ** (n - 1.0)
    h = 1.0
    dh = 0.0
    ratio = dgam / (dt * rate0)
    if C != 0.0 and ratio > 1.0:
        h = 1.0 + C * np.log(ratio)
        dh = C / dgam
    ts = (temp - t_room) / (t_melt - t_room)
    if ts <= 0.0:
        th = 1.0
    elif ts >= 1.0:
        th = 0.0
    else:
        th = 1.0 - ts ** m
    return g * h * th, (dg * h + g * dh) * th


@nb.njit(cache=True)
def _flow_work(code, hp, eps_a, eps_b, dgam, dt, temp):
    """∫ σ_y dεᵖ from εᵖ_n = eps_a to εᵖ_{n+1} = eps_b at the step's rate Δεᵖ/Δt and T_n: the
    plastic work of the step, exact for the rate-independent laws under proportional loading
    (the backward-Euler q_{n+1} Δεᵖ would overcount it by ½ H Δεᵖ² per step)."""
    if code == 0:
        return (hp[0] + 0.5 * hp[1] * (eps_a + eps_b)) * (eps_b - eps_a)
    if code == 1:
        k = (hp[2] + 1.0) / hp[2]
        return hp[0] * hp[1] / k * ((1.0 + eps_b / hp[1]) ** k - (1.0 + eps_a / hp[1]) ** k)
    A, B, n = hp[0], hp[1], hp[2]
    g = A * (eps_b - eps_a) + B / (n + 1.0) * (eps_b ** (n + 1.0) - eps_a ** (n + 1.0))
    sy_b, _ = _flow(code, hp, eps_b, dgam, dt, temp)
    strain_b = A + B * (eps_b ** n if eps_b > 0.0 else 0.0)
    # σ_y = (strain part) × (rate factor) × (thermal factor); the last two are fixed in the step
    return g * (sy_b / strain_b if strain_b > 0.0 else 0.0)


def _j2_points(dF, be_old, eps_old, temp_old, dt, G, code, hp,
               tau_dev, be_new, dgam_out, q_out, work_out, theta_out, status):
    P = dF.shape[0]
    for p in nb.prange(P):
        a = np.empty((3, 3))
        v = np.empty((3, 3))
        w = np.empty(3)
        e = np.empty(3)
        # bᵉ_tr is positive definite even for an inverting ΔF: test the volume change itself
        det = (dF[p, 0, 0] * (dF[p, 1, 1] * dF[p, 2, 2] - dF[p, 1, 2] * dF[p, 2, 1])
               - dF[p, 0, 1] * (dF[p, 1, 0] * dF[p, 2, 2] - dF[p, 1, 2] * dF[p, 2, 0])
               + dF[p, 0, 2] * (dF[p, 1, 0] * dF[p, 2, 1] - dF[p, 1, 1] * dF[p, 2, 0]))
        if not det > 0.0:
            status[p] = 1
            continue
        # trial elastic left Cauchy–Green tensor bᵉ_tr = ΔF bᵉ_n ΔFᵀ
        for i in range(3):
            for j in range(i, 3):
                s = 0.0
                for k in range(3):
                    fik = dF[p, i, k]
                    for m in range(3):
                        s += fik * be_old[p, 3 * k + m] * dF[p, j, m]
                a[i, j] = s
                a[j, i] = s
        _eigh3(a, w, v)
        if w[0] <= 0.0 or w[1] <= 0.0 or w[2] <= 0.0 or not (w[0] + w[1] + w[2] < np.inf):
            status[p] = 1
            continue
        status[p] = 0
        theta = 0.0
        for i in range(3):
            e[i] = 0.5 * np.log(w[i])
            theta += e[i]
        norm2 = 0.0
        for i in range(3):
            e[i] -= theta / 3.0
            norm2 += e[i] * e[i]
        q_tr = G * np.sqrt(6.0 * norm2)
        eps_n = eps_old[p]
        temp = temp_old[p]
        sy0, dsy0 = _flow(code, hp, eps_n, 0.0, dt, temp)
        dgam = 0.0
        if q_tr > sy0:
            # Residual r(x) = q_tr − 3G x − σ_y(εᵖ_n + x, x/Δt, T): r(0) > 0, r(q_tr/3G) ≤ 0.
            lo = 0.0
            hi = q_tr / (3.0 * G)
            rtol = 1e-14 * q_tr
            x = (q_tr - sy0) / (3.0 * G + max(dsy0, 0.0))
            if not (x > lo and x < hi):
                x = 0.5 * (lo + hi)
            sy, dsy = _flow(code, hp, eps_n + x, x, dt, temp)
            r = q_tr - 3.0 * G * x - sy
            dr = -3.0 * G - dsy
            dx_old = hi - lo
            dx = dx_old
            for _it in range(200):
                if r > 0.0:
                    lo = x
                else:
                    hi = x
                if abs(r) <= rtol or hi - lo <= 1e-15 * hi:
                    break
                if (dr >= 0.0 or ((x - hi) * dr - r) * ((x - lo) * dr - r) > 0.0
                        or abs(2.0 * r) > abs(dx_old * dr)):
                    dx_old = dx
                    dx = 0.5 * (hi - lo)
                    x = lo + dx
                else:
                    dx_old = dx
                    dx = r / dr
                    x = x - dx
                sy, dsy = _flow(code, hp, eps_n + x, x, dt, temp)
                r = q_tr - 3.0 * G * x - sy
                dr = -3.0 * G - dsy
            dgam = x
        q = q_tr - 3.0 * G * dgam
        scale = q / q_tr if q_tr > 0.0 else 0.0
        for i in range(3):
            e[i] *= scale
        for i in range(3):
            for j in range(3):
                sb = 0.0
                st = 0.0
                for k in range(3):
                    vv = v[i, k] * v[j, k]
                    sb += np.exp(2.0 * (theta / 3.0 + e[k])) * vv
                    st += 2.0 * G * e[k] * vv
                be_new[p, 3 * i + j] = sb
                tau_dev[p, i, j] = st
        dgam_out[p] = dgam
        q_out[p] = q
        work_out[p] = (_flow_work(code, hp, eps_n, eps_n + dgam, dgam, dt, temp)
                       if dgam > 0.0 else 0.0)
        theta_out[p] = theta


# A parallel launch costs milliseconds when the cores are busy; the few-point calls of tests and
# of small bodies run the same loop serially (prange is range outside a parallel function).
_j2_kernel_parallel = nb.njit(parallel=True, cache=True)(_j2_points)
_j2_kernel_serial = nb.njit(cache=True)(_j2_points)
_SERIAL_BELOW = 512


# ------------------------------------------------------------------------------------------------
# J2 plasticity
# ------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class J2Plasticity:
    """Finite-deformation J2 plasticity (Hencky elasticity, exponential-map radial return).

    density: reference density ρ₀; shear_modulus G; hardening: a hardening law; either
    bulk_modulus K (elastic volumetric response τ_vol = K ln J) or eos (an equation of state
    p(ρ, e), e.g. :class:`~monge.materials.eos.MieGruneisen`, whose reference density should be
    ρ₀). specific_heat c_v (J/kg/K; None: the temperature is not evolved), taylor_quinney β,
    initial_temperature (K), viscous_heating: whether the solver's heating also raises T.

    State: energy, pressure, plastic_strain (equivalent εᵖ), plastic_work (J/kg so far),
    temperature, strain_energy (stored elastic energy per unit mass), von_mises (Cauchy), J,
    density, be (bᵉ, (P, 9)).
    """

    density: float
    shear_modulus: float
    hardening: Hardening
    bulk_modulus: float | None = None
    eos: MieGruneisen | None = None
    specific_heat: float | None = None
    taylor_quinney: float = 0.9
    initial_temperature: float = 294.0
    viscous_heating: bool = True

    def __post_init__(self):
        if (self.bulk_modulus is None) == (self.eos is None):
            raise ValueError("J2Plasticity needs exactly one of bulk_modulus and eos")
        if not (self.density > 0 and self.shear_modulus > 0):
            raise ValueError("density and shear_modulus must be positive")
        if self.specific_heat is not None and not self.specific_heat > 0:
            raise ValueError("specific_heat must be positive")

    @classmethod
    def from_young(cls, density: float, youngs_modulus: float, poisson_ratio: float,
                   hardening: Hardening, **kw):
        K, G = moduli_from_young(youngs_modulus, poisson_ratio)
        if kw.get("eos") is None:
            kw["bulk_modulus"] = K
        return cls(density=density, shear_modulus=G, hardening=hardening, **kw)

    # -- state ------------------------------------------------------------------------------
    def init_state(self, density, energy=None, pressure=None) -> State:
        density = np.asarray(density, dtype=float)
        P = density.shape[0]
        if self.eos is None:
            if pressure is not None and np.any(np.asarray(pressure) != 0.0):
                raise ValueError("a solid with an elastic volumetric response starts "
                                 "stress-free at F = I; give it an EOS to prescribe a pressure")
            e = _as_points(0.0 if energy is None else energy, P)
            p = np.zeros(P)
        elif pressure is not None:
            p = _as_points(pressure, P)
            e = self.eos.energy(density, p)
        else:
            e = _as_points(0.0 if energy is None else energy, P)
            p = self.eos.pressure(density, e)
        return {"energy": e, "pressure": p, "plastic_strain": np.zeros(P),
                "plastic_work": np.zeros(P),
                "temperature": np.full(P, float(self.initial_temperature)),
                "strain_energy": np.zeros(P), "von_mises": np.zeros(P), "J": np.ones(P),
                "density": density.copy(), "be": np.tile(_EYE9, (P, 1))}

    # -- the update -------------------------------------------------------------------------
    def update(self, state: State, kin: Kinematics, heating) -> tuple[np.ndarray, State]:
        dF = np.ascontiguousarray(kin.dF, dtype=float)
        P = dF.shape[0]
        G, rho0 = self.shear_modulus, self.density
        tau_dev = np.empty((P, 3, 3))
        be = np.empty((P, 9))
        dgam, q, work, theta = np.empty(P), np.empty(P), np.empty(P), np.empty(P)
        status = np.empty(P, dtype=np.int64)
        kernel = _j2_kernel_serial if P < _SERIAL_BELOW else _j2_kernel_parallel
        kernel(dF, np.ascontiguousarray(state["be"], dtype=float),
               np.ascontiguousarray(state["plastic_strain"], dtype=float),
               np.ascontiguousarray(state["temperature"], dtype=float), float(kin.dt),
               float(G), int(self.hardening.code), self.hardening.params(), tau_dev, be,
               dgam, q, work, theta, status)
        if status.any():
            raise NumericalError(f"J2 plasticity: inverted or non-finite elastic deformation "
                                 f"at {int(status.sum())} points")
        heat = _as_points(heating, P)
        J = np.exp(theta)
        dissipation = work / rho0
        w_dev = q * q / (6.0 * G * rho0)
        if self.eos is None:
            K = self.bulk_modulus
            w = w_dev + 0.5 * K * theta ** 2 / rho0
            energy = state["energy"] + (w - state["strain_energy"]) + dissipation + heat
            p = -K * theta / J
        else:
            w = w_dev
            e_star = state["energy"] + (w - state["strain_energy"]) + dissipation + heat
            energy, p = self.eos.update_energy(e_star, state["pressure"],
                                               np.asarray(kin.density_old, dtype=float),
                                               np.asarray(kin.density, dtype=float))
        temperature = state["temperature"]
        if self.specific_heat is not None:
            source = self.taylor_quinney * dissipation
            if self.viscous_heating:
                source = source + heat
            temperature = temperature + source / self.specific_heat
        sigma = tau_dev / J[:, None, None] + isotropic(p)
        new = dict(state)
        new.update(energy=energy, pressure=p, plastic_strain=state["plastic_strain"] + dgam,
                   plastic_work=state["plastic_work"] + dissipation,
                   temperature=temperature, strain_energy=w, von_mises=q / J, J=J,
                   density=np.asarray(kin.density, dtype=float).copy(), be=be)
        return sigma, new

    def stress(self, state: State) -> np.ndarray:
        P = state["J"].shape[0]
        w, v = np.linalg.eigh(state["be"].reshape(P, 3, 3))
        eps = 0.5 * np.log(w)
        dev = eps - eps.sum(axis=1, keepdims=True) / 3.0
        tau = np.einsum("pik,pk,pjk->pij", v, 2.0 * self.shear_modulus * dev, v)
        return tau / state["J"][:, None, None] + isotropic(state["pressure"])

    def bulk_tangent(self, state: State) -> np.ndarray:
        """Tangent bulk modulus ρ dp/dρ: K(1 − ln J)/J for the Hencky volumetric energy
        (p = −K ln J/J), the isentropic K_s of the EOS otherwise."""
        if self.eos is not None:
            return self.eos.bulk_modulus(state["density"], state["energy"])
        J = state["J"]
        return self.bulk_modulus * np.maximum(1.0 - np.log(J), 0.01) / J

    def sound_speed(self, state: State) -> np.ndarray:
        """Longitudinal wave speed √((K_t + 4/3 G/J)/ρ) (G/J: the Cauchy shear stiffness of
        the Hencky model); with the Mie–Grüneisen EOS √(c₀² + 4G/3ρ₀) at the reference state."""
        rho = state["density"]
        return np.sqrt((self.bulk_tangent(state) + 4.0 / 3.0 * self.shear_modulus / state["J"])
                       / rho)

    def fields(self, state: State) -> dict[str, np.ndarray]:
        return {k: state[k] for k in ("pressure", "energy", "plastic_strain", "temperature",
                                      "von_mises", "J")}
