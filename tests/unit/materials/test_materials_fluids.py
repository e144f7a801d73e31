"""The fluid materials behind the material interface (monge.materials.fluids) and the
artificial viscosity (monge.materials.viscosity), called the way the flow solver calls them."""

import numpy as np
import pytest

from monge.materials.base import Kinematics
from monge.materials.fluids import IdealGas, Tait, viscous_stress
from monge.materials.viscosity import artificial_viscosity


def uniaxial(stretch_old, stretch_new, rho0, dt=1e-3):
    """Kinematics of one point under uniaxial strain, F = diag(s, 1, 1)."""
    s0 = np.atleast_1d(np.asarray(stretch_old, float))
    s1 = np.atleast_1d(np.asarray(stretch_new, float))
    P = s1.shape[0]
    F = np.broadcast_to(np.eye(3), (P, 3, 3)).copy()
    dF = F.copy()
    F[:, 0, 0] = s1
    dF[:, 0, 0] = s1 / s0
    return Kinematics(F, dF, rho0 / s1, rho0 / s0, dt)


def compress(material, state, rho0, s_end, steps, heating=0.0):
    """Drive the state along s = 1 → s_end (uniaxial strain) in equal steps."""
    s = np.linspace(1.0, s_end, steps + 1)
    for a, b in zip(s[:-1], s[1:], strict=True):
        stress, state = material.update(state, uniaxial(a, b, rho0), np.full(1, heating))
    return stress, state


# --- ideal gas ---------------------------------------------------------------------------------

def test_ideal_gas_initial_state_from_pressure_or_energy():
    gas = IdealGas(adiabatic_index=1.4)
    rho = np.array([1.0, 0.125])
    a = gas.init_state(rho, pressure=np.array([1.0, 0.1]))
    assert a["energy"] == pytest.approx([2.5, 2.0], rel=1e-15)
    b = gas.init_state(rho, energy=a["energy"])
    assert b["pressure"] == pytest.approx([1.0, 0.1], rel=1e-15)
    assert np.allclose(gas.stress(a), -np.einsum("p,ij->pij", a["pressure"], np.eye(3)))


@pytest.mark.parametrize("gamma", [1.4, 5.0 / 3.0])
def test_ideal_gas_isentropic_compression_second_order(gamma):
    """Without artificial viscosity the trapezoidal pressure work keeps p ρ^-γ constant up to
    O(Δv²) over a path: halving the step divides the drift of the adiabat by four."""
    gas = IdealGas(adiabatic_index=gamma)
    rho0 = 1.3
    drift = []
    for steps in (50, 100):
        state = gas.init_state(np.array([rho0]), pressure=np.array([0.7]))
        K0 = state["pressure"][0] / rho0**gamma
        stress, state = compress(gas, state, rho0, 0.5, steps)  # ρ doubles
        rho = state["density"][0]
        assert rho == pytest.approx(2 * rho0, rel=1e-14)
        assert stress[0, 0, 0] == pytest.approx(-state["pressure"][0], rel=1e-14)
        drift.append(abs(state["pressure"][0] / rho**gamma / K0 - 1.0))
    assert drift[1] < 1e-4
    assert drift[0] / drift[1] == pytest.approx(4.0, rel=0.1)


def test_ideal_gas_cycle_returns_to_initial_state():
    """Compress and expand back through the same densities: the trapezoidal work cancels
    exactly, so a reversible cycle leaves the energy as it was (round-off)."""
    gas = IdealGas(adiabatic_index=1.4)
    state = gas.init_state(np.array([1.0]), pressure=np.array([1.0]))
    e0 = state["energy"].copy()
    _, state = compress(gas, state, 1.0, 0.6, 40)
    assert state["energy"][0] > e0[0] * 1.2  # heated by compression
    s = np.linspace(0.6, 1.0, 41)
    for a, b in zip(s[:-1], s[1:], strict=True):
        _, state = gas.update(state, uniaxial(a, b, 1.0), np.zeros(1))
    assert state["energy"][0] == pytest.approx(e0[0], rel=1e-13)


def test_ideal_gas_heating_goes_into_internal_energy():
    gas = IdealGas(adiabatic_index=1.4)
    state = gas.init_state(np.array([2.0]), pressure=np.array([1.0]))
    _, new = gas.update(state, uniaxial(1.0, 1.0, 2.0), np.array([0.25]))
    assert new["energy"][0] == pytest.approx(state["energy"][0] + 0.25, rel=1e-15)
    assert new["pressure"][0] == pytest.approx(0.4 * 2.0 * new["energy"][0], rel=1e-15)


def test_ideal_gas_sound_speed_is_isentropic_derivative():
    gam = 1.4
    gas = IdealGas(adiabatic_index=gam)
    rho = np.array([1.0, 0.125, 5.99924])
    p = np.array([1.0, 0.1, 460.894])
    c = gas.sound_speed(gas.init_state(rho, pressure=p))
    K = p / rho**gam
    eps = 1e-6 * rho
    dpdrho = K * ((rho + eps) ** gam - (rho - eps) ** gam) / (2 * eps)
    assert c == pytest.approx(np.sqrt(dpdrho), rel=1e-8)
    assert c[0] == pytest.approx(np.sqrt(1.4), rel=1e-15)


# --- Tait --------------------------------------------------------------------------------------

def test_tait_inverse_is_identity():
    w = Tait(density=1000.0, sound_speed0=40.0, exponent=7.0, background_pressure=1e3)
    rho = np.linspace(990.0, 1030.0, 41)
    assert w.density_at(w.pressure(rho)) == pytest.approx(rho, rel=1e-13)
    p = np.linspace(-1e4, 1e5, 23)
    assert w.pressure(w.density_at(p)) == pytest.approx(p, rel=1e-10, abs=1e-6)
    assert w.pressure(np.array([1000.0]))[0] == pytest.approx(1e3, rel=1e-15)


def test_tait_cutoff_limits_tension():
    w = Tait(density=1000.0, sound_speed0=40.0, cutoff=0.0)
    p = w.pressure(np.array([990.0, 1000.0, 1010.0]))
    assert p[0] == 0.0 and p[1] == 0.0 and p[2] > 0


def test_tait_sound_speed_is_derivative():
    w = Tait(density=1000.0, sound_speed0=1480.0)
    rho = np.array([995.0, 1000.0, 1020.0])
    c = w.sound_speed(w.init_state(rho))
    eps = 1e-4
    dpdrho = (w.pressure(rho + eps) - w.pressure(rho - eps)) / (2 * eps)
    assert c == pytest.approx(np.sqrt(dpdrho), rel=1e-6)
    assert c[1] == pytest.approx(1480.0, rel=1e-15)
    assert w.B == pytest.approx(1000.0 * 1480.0**2 / 7.0, rel=1e-15)


def test_tait_energy_is_the_elastic_energy_of_compression():
    """e = ∫ p/ρ² dρ along the path, second order in the step; a cycle returns it to zero."""
    rho0, c0, g = 1000.0, 40.0, 7.0
    w = Tait(density=rho0, sound_speed0=c0, exponent=g)
    B = w.B
    state = w.init_state(np.array([rho0]))
    _, state = compress(w, state, rho0, 0.98, 200)
    rho = state["density"][0]
    exact = B * ((rho ** (g - 1) - rho0 ** (g - 1)) / ((g - 1) * rho0**g) + 1 / rho - 1 / rho0)
    assert state["energy"][0] == pytest.approx(exact, rel=1e-5)
    s = np.linspace(0.98, 1.0, 201)
    for a, b in zip(s[:-1], s[1:], strict=True):
        _, state = w.update(state, uniaxial(a, b, rho0), np.zeros(1))
    assert abs(state["energy"][0]) < 1e-9 * exact


# --- viscosity ---------------------------------------------------------------------------------

def simple_shear(rate, dt, P=1):
    dF = np.broadcast_to(np.eye(3), (P, 3, 3)).copy()
    dF[:, 0, 1] = rate * dt
    return dF


@pytest.mark.parametrize("material", [
    IdealGas(adiabatic_index=1.4, viscosity=0.3),
    Tait(density=1000.0, sound_speed0=40.0, viscosity=0.3),
], ids=["ideal-gas", "tait"])
def test_newtonian_simple_shear(material):
    """Simple shear v = γ̇ y e_x: τ_xy = μ γ̇, no normal viscous stress, heat μ γ̇² Δt/ρ."""
    mu, rate, dt = 0.3, 2.5, 1e-3
    rho = np.array([1000.0])
    state = material.init_state(rho, pressure=np.array([1e3])) if isinstance(
        material, IdealGas) else material.init_state(rho)
    dF = simple_shear(rate, dt)
    kin = Kinematics(dF, dF, rho, rho, dt)
    D = kin.rate_of_deformation()
    assert D[0, 0, 1] == pytest.approx(0.5 * rate, rel=1e-12)
    stress, new = material.update(state, kin, np.zeros(1))
    assert stress[0, 0, 1] == pytest.approx(mu * rate, rel=1e-12)
    assert stress[0, 1, 0] == pytest.approx(mu * rate, rel=1e-12)
    p = new["pressure"][0]
    assert np.allclose(np.diag(stress[0]), -p, rtol=0, atol=1e-12 * max(abs(p), 1.0))
    assert new["energy"][0] - state["energy"][0] == pytest.approx(
        dt * mu * rate**2 / rho[0], rel=1e-9)


def test_viscous_stress_deviatoric_and_bulk():
    D = np.zeros((2, 3, 3))
    D[0] = np.diag([1.0, 1.0, 1.0])  # pure dilatation
    D[1, 0, 1] = D[1, 1, 0] = 0.5  # shear
    tau = viscous_stress(D, 2.0)
    assert np.allclose(tau[0], 0.0, atol=1e-15)  # Stokes: no bulk viscosity
    assert tau[1, 0, 1] == pytest.approx(2.0)
    tau_b = viscous_stress(D, 2.0, bulk_viscosity=0.5)
    assert np.allclose(tau_b[0], 1.5 * np.eye(3))  # μ_b tr D I
    assert np.trace(tau[1]) == pytest.approx(0.0, abs=1e-15)


def test_no_viscosity_no_viscous_stress():
    gas = IdealGas(adiabatic_index=1.4)
    state = gas.init_state(np.array([1.0]), pressure=np.array([1.0]))
    dF = simple_shear(3.0, 1e-2)
    stress, new = gas.update(state, Kinematics(dF, dF, np.ones(1), np.ones(1), 1e-2),
                             np.zeros(1))
    assert stress[0, 0, 1] == 0.0 and new["energy"][0] == state["energy"][0]


# --- artificial viscosity ----------------------------------------------------------------------

def test_artificial_viscosity_zero_in_expansion():
    div = np.array([0.0, 1e-8, 0.3, 50.0])
    q = artificial_viscosity(div, np.full(4, 2.0), np.full(4, 1.5), 0.01, 0.2, 1.5)
    assert np.all(q == 0.0)


def test_artificial_viscosity_in_compression():
    """q = ρ (c_Q ℓ tr D)² − ρ c_L c ℓ tr D, positive and growing with the compression rate."""
    rho, c, ell, cl, cq = 2.0, 1.5, 0.01, 0.2, 1.5
    div = -np.array([0.1, 1.0, 10.0, 100.0])
    q = artificial_viscosity(div, np.full(4, rho), np.full(4, c), ell, cl, cq)
    expected = rho * ((cq * ell * div) ** 2 - cl * c * ell * div)
    assert q == pytest.approx(expected, rel=1e-14)
    assert np.all(q > 0) and np.all(np.diff(q) > 0)
    assert artificial_viscosity(div, np.full(4, rho), np.full(4, c), ell, 0.0, 0.0).max() == 0.0


def test_midpoint_velocity_gradient_is_the_solve_it_replaces_to_round_off():
    """L = (ΔF − I) H⁻¹/Δt, H = ½(I + ΔF), by the adjugate kernel against numpy's pivoted
    solve, for increments up to 20 % (beyond any CFL-limited step), to a few ulps of |L|
    times the condition number of H; and exact for a rigid rotation's increment: L skew."""
    rng = np.random.default_rng(7)
    dt = 1e-3
    dF = np.eye(3) + 0.2 * rng.uniform(-1.0, 1.0, (200, 3, 3))
    L = Kinematics(dF, dF, np.ones(200), np.ones(200), dt).velocity_gradient()
    eye = np.eye(3)
    half = 0.5 * (eye + dF)
    ref = np.linalg.solve(half.transpose(0, 2, 1), (dF - eye).transpose(0, 2, 1)
                          ).transpose(0, 2, 1) / dt
    cond = np.linalg.cond(half)
    err = np.abs(L - ref).max(axis=(1, 2)) / np.abs(ref).max(axis=(1, 2))
    assert np.all(err <= 16 * np.finfo(float).eps * cond)
    # ΔF = exp(W Δt) of a spin W: the Cayley midpoint rule gives L = W to second order, and
    # L is skew (D = 0) exactly up to round-off
    c, s = np.cos(0.01), np.sin(0.01)
    R = np.array([[[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]])
    D = Kinematics(R, R, np.ones(1), np.ones(1), dt).rate_of_deformation()
    assert np.abs(D).max() <= 8 * np.finfo(float).eps / dt
