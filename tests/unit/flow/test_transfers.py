"""The velocity transfers of the flow solver (docs/flow.md "Velocity transfer", "Transfers:
energy and stability"; issue 15, item 3): momentum exact for every transfer, the energy of
colliding elastic blocks kept by the default one, the period of a linear standing wave and
where its error comes from, and a liquid at rest."""

import functools
import math

import numpy as np
import pytest
from scipy.optimize import brentq, curve_fit

from monge.case import load_case
from monge.solvers import flow
from monge.solvers.flow.energy import momentum
from monge.solvers.flow.state import material_field

RUBBER = {"model": "neo-hookean", "density": 1000.0, "shear_modulus": 1e6,
          "bulk_modulus": 3e6}


def blocks(transfer="auto", end=0.05, speed_b=-10.0):
    """Two rubber blocks meeting head-on at ±10 m/s (Sulsky, Chen & Schreyer, CMAME 118 (1994)
    179, the colliding disks, here as squares under penalty contact): no walls, no gravity, no
    friction. They touch at t = 0.005 s; a compression wave crosses a block (0.5 m at
    c = √((K + 4μ/3)/ρ) = 66 m/s) in 7.6 ms, so by t = 0.05 s they have bounced apart."""
    return {"problem": "flow", "dim": 2, "name": "blocks",
            "domain": {"shape": "box", "lower": [0, 0], "upper": [3, 1], "walls": False},
            "discretization": {"h": 0.05, "transfer": transfer},
            "materials": {"rubber": RUBBER},
            "bodies": [
                {"name": "a", "shape": "box", "lower": [0.2, 0.3], "upper": [0.7, 0.7],
                 "material": "rubber", "initial": {"velocity": ["10", "0"]}},
                {"name": "b", "shape": "box", "lower": [0.8, 0.3], "upper": [1.3, 0.7],
                 "material": "rubber", "initial": {"velocity": [str(speed_b), "0"]}}],
            "contact": {}, "time": {"end": end}, "output": {"vtk": False, "plot": False}}


def run(case, every=1):
    """The model and every ``every``-th state of a run to ``time.end`` (the last included)."""
    model, state = flow.init(load_case(case))
    end = case["time"]["end"]
    states = [state]
    while state.t < end * (1 - 1e-12):
        state = flow.step(model, state, min(flow.stable_dt(model, state), end - state.t))
        if state.step % every == 0 or state.t >= end * (1 - 1e-12):
            states.append(state)
    return model, states


@pytest.mark.parametrize("transfer", ["apic", "flip", "nodal"])
def test_every_transfer_keeps_momentum_through_a_collision(transfer):
    # Internal and contact forces sum to zero and every transfer hands the momentum on
    # exactly (docs/flow.md "Velocity transfer"): Σ p stays at its initial value (the blocks
    # meet at +10 and −6 m/s) to round-off of Σ m |v|.
    model, states = run(blocks(transfer, end=0.015, speed_b=-6.0))
    m = states[0].mass
    p0 = m @ states[0].velocity
    scale = float(np.sum(m * np.linalg.norm(states[0].velocity, axis=1)))
    assert np.linalg.norm(p0) > 0.1 * scale
    for s in states:
        assert np.all(np.abs(momentum(s) - p0) < 1e-13 * scale)
        assert np.all(np.abs(m @ s.velocity - p0) < 1e-13 * scale)


def test_colliding_elastic_blocks_keep_their_energy_with_the_default_transfer():
    # Issue 15, item 3: under 5 % of the energy lost through the collision. Solids default to
    # the nodal transfer (resolved_transfer), which does not project the velocity through the
    # points. The total energy E = K + U + E_contact stays within 1.7 % (measured); U holds the
    # heat of the artificial viscosity, 41 % of E₀ here (the next test takes it away).
    model, states = run(blocks(), every=5)
    assert model.case.discretization.transfer == "auto"
    assert states[0].node_momentum is not None  # auto → nodal: both bodies are solids
    e0 = flow.energies(model, states[0])["energy"]
    energy = np.array([flow.energies(model, s)["energy"] for s in states])
    assert energy.min() > 0.95 * e0 and energy.max() < 1.05 * e0
    # It was a collision: the blocks bounced, their centres of mass now move apart.
    a, b = model.point_slices
    last = states[-1]
    m = last.mass
    va = float(m[a] @ last.velocity[a, 0]) / m[a].sum()
    vb = float(m[b] @ last.velocity[b, 0]) / m[b].sum()
    assert va < 0 < vb


def mechanical_energy(model, state):
    """K + the stored elastic energy Σ m_p w_p + the contact springs: E without any heat."""
    e = flow.energies(model, state)
    w = material_field(state, "strain_energy")
    return e["energy_kinetic"] + float(state.mass @ w) + e["energy_potential"]


def test_colliding_elastic_blocks_keep_their_mechanical_energy_without_viscosity():
    # The same collision with the artificial viscosity off: nothing should turn the motion
    # into heat. The nodal transfer keeps the mechanical energy K + strain + contact within
    # 5 % (measured: 3.5 % lost, 2.3 % of it booked as transfer loss when the reconnection
    # moves mass between nodes; APIC keeps 43 %). With the default viscosity (c_L = 0.2,
    # c_Q = 1.5) 41 % of it becomes heat: docs/flow.md "Transfers".
    case = blocks()
    case["artificial_viscosity"] = {"linear": 0.0, "quadratic": 0.0}
    model, states = run(case, every=5)
    assert flow.energies(model, states[-1])["artificial_viscosity_heat"] == 0.0
    mechanical = np.array([mechanical_energy(model, s) for s in states])
    assert mechanical.min() > 0.95 * mechanical[0] and mechanical.max() < 1.05 * mechanical[0]


G = 9.81


def standing_wave(h, L=1.0, H=0.5, amplitude=0.01, c0=20.0, periods=1.5):
    """A linear standing wave in a walled 2D tank of length L, water depth H: the first mode,
    k = π/L, ω² = g k tanh(kH) (Lamb, Hydrodynamics, §227), started from a flat surface with the
    velocity of the potential φ = (A ω / k) cosh(ky)/sinh(kH) cos(kx) at its largest, A ≤ 2 % of H.
    The water is Tait's with c₀ = 9 √(gH) by default; the pressure starts hydrostatic."""
    k = math.pi / L
    omega = math.sqrt(G * k * math.tanh(k * H))
    a = amplitude * omega / math.sinh(k * H)
    case = {"problem": "flow", "dim": 2, "name": "standing_wave",
            "domain": {"shape": "box", "lower": [0, 0], "upper": [L, 2 * H]},
            "discretization": {"h": h},
            "materials": {"water": {"model": "tait", "density": 1000.0, "sound_speed": c0}},
            "bodies": [{"name": "water", "shape": "box", "lower": [0, 0], "upper": [L, H],
                        "material": "water",
                        "initial": {"pressure": f"1000 * {G} * ({H} - y)",
                                    "velocity": [f"-{a} * cosh({k} * y) * sin({k} * x)",
                                                 f"{a} * sinh({k} * y) * cos({k} * x)"]}}],
            "physics": {"gravity": [0, -G]},
            "time": {"end": periods * 2 * math.pi / omega},
            "output": {"vtk": False, "plot": False}}
    return case, 2 * math.pi / omega


def compressible_period(c0, L=1.0, H=0.5):
    """The first mode's period in the same tank filled with a barotropic liquid of sound speed
    c₀ in hydrostatic equilibrium: v = ∇φ, φ_t = −p′/ρ₀, and continuity with ρ₀′ = −ρ₀ g/c²
    give ∇²φ − (g/c²) φ_y − φ_tt/c² = 0, with φ_y = 0 on the floor and φ_tt + g φ_y = 0 at the
    surface. For φ = f(y) cos(kx) cos(ωt), f = e^{m₁y} − (m₁/m₂) e^{m₂y},
    m = g/2c² ± √(g²/4c⁴ + k² − ω²/c²); ω is the root of g f′(H) = ω² f(H). It tends to
    ω² = g k tanh(kH) as c₀ → ∞ (0.05 % longer at c₀ = 20 m/s, 0.20 % at 10)."""
    k = math.pi / L
    a = G / c0**2

    def surface(w):
        s = math.sqrt(a * a / 4 + k * k - w * w / c0**2)
        m1, m2 = a / 2 + s, a / 2 - s
        f = math.exp(m1 * H) - m1 / m2 * math.exp(m2 * H)
        df = m1 * (math.exp(m1 * H) - math.exp(m2 * H))
        return G * df - w * w * f

    w0 = math.sqrt(G * k * math.tanh(k * H))
    return 2 * math.pi / brentq(surface, 0.5 * w0, 1.5 * w0)


def measured_period(h, **discretization):
    """(period, theory, energy lost per period): the horizontal centre of mass x_c(t) − L/2
    (exact: Σ m_p x_p) swings as the surface tilts, ∝ sin(ωt); a damped sine fitted to it.
    ``discretization`` adds keys to the case's table."""
    return measured_wave(h, **discretization)[:3]


def measured_wave(h, c0=20.0, cfl=None, **discretization):
    """:func:`measured_period` and the mechanical energy the run dissipated per period, over
    the wave's energy (its initial K, the surface being flat): the heat of the artificial
    viscosity, the transfers' booked loss, the walls' work taken, and the drift of the books
    (E − W_wall − W_stab + D_transfer, zero but for the scheme's error). ``c0`` is the water's
    sound speed, ``cfl`` the case's ``[time] cfl`` (default 0.3)."""
    return _wave(h, c0, cfl, tuple(sorted(discretization.items())))


@functools.cache
def _wave(h, c0, cfl, discretization):
    """:func:`measured_wave`, run once per set of arguments (two tests share the H/10 run)."""
    case, period = standing_wave(h, c0=c0)
    case["discretization"] |= dict(discretization)
    if cfl is not None:
        case["time"]["cfl"] = cfl
    model, states = run(case)
    M = states[0].mass.sum()
    t = np.array([s.t for s in states])
    xc = np.array([s.mass @ s.points[:, 0] / M - 0.5 for s in states])

    def wave(t, A, lam, w, phase, b):
        return A * np.exp(-lam * t) * np.sin(w * t + phase) + b

    p, _ = curve_fit(wave, t, xc, p0=[-0.004, 0.0, 2 * math.pi / period, 0.0, 0.0])
    T = 2 * math.pi / p[2]
    first, last = (flow.energies(model, s) for s in (states[0], states[-1]))

    def books(e):
        return e["energy"] - e["wall_work"] - e["stabilization_work"] + e["transfer_loss"]

    lost = (last["artificial_viscosity_heat"] + last["transfer_loss"] - last["wall_work"]
            + abs(books(last) - books(first)))
    per_period = lost / first["energy_kinetic"] / (t[-1] / period)
    return T, period, 1 - math.exp(-2 * p[1] * T), per_period


# The nodal transfer on pinned simplices, at cfl 0.9: its period, fitted damping and energy
# loss per period are those of cfl 0.3 to 1e-4 (measured at H/5 and H/10: −10.63 % and −2.74 %,
# 0.47 and 0.17, 1.50 % and 0.25 % at both), as they should be: the stable step is set by the
# sound speed, and the central difference's error in the wave, O((ω Δt)²), is ~1e-8. Three
# times fewer steps than the default 0.3. (APIC's transfer loss is per step: its test keeps 0.3.)
NODAL = {"transfer": "nodal", "pin_volume": "on", "cfl": 0.9}


@pytest.mark.long  # beyond the CI budget (83 s in CI): pytest -m long
@pytest.mark.slow
def test_standing_wave_period_converges_to_linear_theory():
    # The default transfer for water is APIC (20 s on one core, 83 s in CI; moved out of CI
    # in session 10, its assertions unchanged; CI asserts the order with the nodal transfer in
    # the next test). Issue 15 asks for the period within 1 % and < 1 % of the energy lost per
    # period; neither is reached (docs/flow.md "Transfers": measured −5.4 % and 52 % per period
    # at h = H/5, −2.7 % and 17 % at H/10). Asserted: the error at H/10 below 3 %, and both the
    # period error and the damping converging as h halves (observed orders 0.99 and 1.6;
    # asserted ≥ 0.8).
    coarse, theory, loss_coarse = measured_period(0.1)
    fine, _, loss_fine = measured_period(0.05)
    e_coarse, e_fine = abs(coarse / theory - 1), abs(fine / theory - 1)
    assert e_fine < 0.03
    assert e_fine < 2**-0.8 * e_coarse
    assert 0 < loss_fine < 2**-0.8 * loss_coarse


@pytest.mark.slow
def test_standing_wave_with_the_nodal_transfer_on_pinned_simplices():
    # The nodal transfer, stable for a liquid at rest once the volume and the weight act on the
    # simplices (pin_volume = "on"; the test of the liquid at rest below), projects nothing
    # (H/5 and H/10, 1.5 periods, cfl 0.9: 4 s on one core, against 20 s for the APIC test
    # above at the same load, session 10). Issue 15: the period within 1 % and < 1 % of the
    # energy lost per period (docs/flow.md "Transfers: energy and stability").
    # - The energy: the mechanical energy dissipated (viscosity heat, transfer loss, wall work,
    #   the books' drift) per period, over the wave's: measured 1.5 % at H/5, 0.25 % at H/10
    #   over 1.5 periods (the books drift by 7e-4 of the wave's energy). Asserted: < 1 % at
    #   H/10, the target, and falling with h. Over five periods it is 2.0 % at H/10: a slower
    #   nodal growth sets in after two periods and the viscosity heats it.
    # - The fitted damping of x_c over 1.5 periods is not that loss: 47 % at H/5, 17 % at H/10,
    #   from the first period, where the continuum's mode, not a mode of the discrete tank,
    #   shares its energy with others. Asserted: it falls with h (observed order 1.4).
    # - The period: −10.6 % at H/5, −2.74 % at H/10 over 1.5 periods (−0.86 % at H/20, the long
    #   test below): second order, the stiffness of the discrete volume constraint (the next
    #   test). Asserted: below 3 % at H/10 and falling at order ≥ 1.5 (observed 1.95).
    coarse, theory, fit_coarse, lost_coarse = measured_wave(0.1, **NODAL)
    fine, _, fit_fine, lost_fine = measured_wave(0.05, **NODAL)
    e_coarse, e_fine = abs(coarse / theory - 1), abs(fine / theory - 1)
    assert 0 < lost_fine < 0.01
    assert lost_fine < lost_coarse
    assert e_fine < 0.03
    assert e_fine < 2**-1.5 * e_coarse
    assert 0 < fit_fine < 0.5 * fit_coarse


@pytest.mark.slow
def test_the_standing_wave_period_error_is_the_stiffness_of_the_volume_constraint():
    # Where the period error comes from (docs/flow.md "Where the period error comes from").
    # With γ = 4 the LME shape functions of the Kuhn mesh are nearly its piecewise linear ones
    # (γ = 8 gives the same period to 1e-4), and each point, one per triangle, keeps its own
    # volume: the constraint count of the P1–P0 triangles that lock (Nagtegaal, Parks & Rice,
    # CMAME 4 (1974) 153). The interpolant of the wave's divergence-free velocity has an
    # element-wise divergence of O(h |∇²v|), which the bulk modulus ρc₀² resists: an extra
    # stiffness of relative size ∝ c₀²h²k³/g that shortens the period. So the error is a
    # function of c₀h, not of h: halving c₀ at H/5 gives nearly the error of halving h
    # (measured against the compressible tank of each c₀: −2.43 % at (H/5, c₀ = 10), −2.79 % at
    # (H/10, 20), −10.7 % at (H/5, 20); −11.3 % at (H/10, 40)). A geometric cause (the
    # discrete tank's length or depth half a cell off) would depend on h alone: (H/5, 10) would
    # be off by 10 % like (H/5, 20). The continuum's compressibility is taken out
    # (compressible_period: 0.05 % at c₀ = 20, 0.20 % at 10). Bounds: the two errors of
    # c₀h = 1 agree to a third (measured 0.13) and that of c₀h = 2 is over three times larger
    # (measured 4.4). One extra run at H/5 (≈ 1 s); the others are the previous test's.
    coarse = measured_wave(0.1, **NODAL)[0]
    fine = measured_wave(0.05, **NODAL)[0]
    soft = measured_wave(0.1, c0=10.0, **NODAL)[0]
    stiff, loose = compressible_period(20.0), compressible_period(10.0)
    e_coarse, e_fine, e_soft = 1 - coarse / stiff, 1 - fine / stiff, 1 - soft / loose
    assert 0 < e_fine and 0 < e_soft  # the discrete tank is too stiff: the period too short
    assert abs(e_soft - e_fine) < e_fine / 3
    assert e_soft < 0.3 * e_coarse


@pytest.mark.long  # 32 s on one core at H/20 (160 s on the loaded machine): pytest -m long
@pytest.mark.slow
def test_standing_wave_period_within_one_percent_at_h_over_20():
    # Issue 15, item 3, at H/20 (the nodal transfer on pinned simplices, 1.5 periods): the
    # period within 1 % of ω² = g k tanh(kH) and under 1 % of the energy lost per period.
    # Measured −0.86 % (−0.91 % against the compressible tank's period) and 0.05 % per period,
    # the same at cfl 0.3 and 0.9; the order of the period error from H/10 is 1.67.
    period, theory, _, lost = measured_wave(0.025, **NODAL)
    assert abs(period / theory - 1) < 0.01
    assert 0 < lost < 0.01


def kinetic_history(case, transfer=None):
    """(model, t, K, the initial and the last state) every 10 steps."""
    if transfer is not None:
        case["discretization"]["transfer"] = transfer
    model, states = run(case, every=10)
    t = np.array([s.t for s in states])
    K = np.array([flow.energies(model, s)["energy_kinetic"] for s in states])
    return model, t, K, states[0], states[-1]


def test_a_liquid_at_rest_stays_at_rest_with_the_default_transfer():
    # The tank of the standing wave with the water at rest (h = H/5, two periods, ≈ 10 s):
    # the hydrostatic start is not the discrete equilibrium, and K holds what it releases
    # (measured ≤ 8e-3 J, 3 % of the wave's 0.25 J); a stable rest state lets it decay, never
    # grow. auto resolves to APIC for a liquid (resolved_transfer).
    case, period = standing_wave(0.1, amplitude=0.0, periods=2.0)
    model, t, K, first, _ = kinetic_history(case)
    assert model.case.discretization.transfer == "auto"
    assert first.velocity_gradient is not None and first.node_momentum is None  # APIC
    assert K[t > period].max() <= K[t <= period].max()



def test_a_liquid_at_rest_stays_at_rest_with_the_nodal_transfer_on_pinned_simplices():
    # The same tank with the nodal transfer, the volume pinned by the simplices
    # (pin_volume = "on") and, pinned, the weight on the same simplices (volume.simplex_gravity):
    # the rest state is a minimum of the discrete energy, and the nodal transfer, which damps
    # nothing, keeps it (docs/flow.md "Transfers: energy and stability"). Measured: K at most
    # 2.2e-3 J over two periods and not growing, where the weight on the LME geometry grew K
    # ×20 in 0.9 s (1.3 J by 1.2 s, 104 J by 2.4 s) and unpinned ×30 in 0.1 s. (At H/10 a
    # slower growth remains after two periods, 3.7e-4 → 6.4e-3 J in 3 s: not cured.) Bounds: what
    # the hydrostatic start releases, at most 2 % of the energy ¼ ρ g A² L of a standing wave
    # of 2 % of H; it must not grow: the nodal transfer damps nothing, so the start's misfit
    # oscillates with a constant maximum (measured ratio of the second period's to the first's
    # 0.98), where the old growth gave ×25 per period (asserted ≤ 1.5); the energy books close
    # (the weight's change of geometry is booked with the correction's work) to 1e-6 of E
    # (measured 3.5e-7: the scheme's O(Δt²) error).
    case, period = standing_wave(0.1, amplitude=0.0, periods=2.0)
    case["discretization"] |= {"transfer": "nodal", "pin_volume": "on"}
    model, states = run(case, every=10)
    assert model.pinned is not None and states[0].node_momentum is not None
    t = np.array([s.t for s in states])
    e = [flow.energies(model, s) for s in states]
    K = np.array([x["energy_kinetic"] for x in e])
    wave_energy = 0.25 * 1000.0 * G * 0.01**2 * 1.0
    assert K.max() < 0.02 * wave_energy
    assert K[t > period].max() <= 1.5 * K[t <= period].max()
    books = np.array([x["energy"] - x["stabilization_work"] - x["wall_work"]
                      + x["transfer_loss"] for x in e])
    assert np.abs(books - books[0]).max() < 1e-6 * abs(books[0])


def test_the_weight_on_the_simplices_keeps_momentum_exact():
    # A water block falling freely (no walls), pinned, nodal transfer: the weight shared by the
    # vertices of the simplices sums to M g (volume.simplex_gravity), so Σ l_a = l₀ + M g t to
    # round-off (l is the momentum at the half step, t − Δt/2, of the central difference); the
    # difference from the LME weight m_a g sums to zero.
    case, _ = standing_wave(0.1, amplitude=0.0)
    case["domain"]["walls"] = False
    case["discretization"] |= {"transfer": "nodal", "pin_volume": "on"}
    case["time"]["end"] = 0.05
    model, states = run(case)
    assert model.pinned is not None
    M = states[0].mass.sum()
    scale = M * G * states[-1].t
    for s in states:
        p = momentum(s)
        t_half = s.t - 0.5 * s.dt_old
        assert abs(p[0]) < 1e-13 * scale and abs(p[1] + M * G * t_half) < 1e-13 * scale


def test_apic_momentum_and_transfer_heat_are_their_formulas_to_round_off():
    """The fused per-point passes of transfer.momentum and transfer.transfer_heat against the
    formulas written out in numpy (docs/flow.md "Transfer heat"), on a state of a 2D gas
    with APIC, to the round-off of each term's magnitude; and Σ_a l_a = Σ_p m_p v_p."""
    from monge.core.transport import interpolate, scatter
    from monge.solvers.flow import transfer

    case = load_case({
        "problem": "flow", "dim": 2, "name": "apic",
        "domain": {"shape": "box", "lower": [0.0, 0.0], "upper": [1.0, 1.0]},
        "discretization": {"h": 0.1, "transfer": "apic"},
        "material": {"model": "ideal-gas", "adiabatic_index": 1.4},
        "initial": {"density": "1", "pressure": "1",
                    "velocity": ["0.1*sin(pi*x)*cos(pi*y)", "-0.1*cos(pi*x)*sin(pi*y)"]},
        "time": {"end": 1.0}, "output": {"vtk": False, "plot": False}})
    model, state = flow.init(case)
    for _ in range(3):
        state = flow.step(model, state, flow.stable_dt(model, state))
    sf, m, v, C = state.sf, state.mass, state.velocity, state.velocity_gradient
    assert C is not None
    eps = np.finfo(float).eps
    # momentum: l_a = Σ_p N_ap m_p (v_p + C_p (x_a − x̄_p))
    xbar = interpolate(sf, state.nodes)
    mC = m[:, None, None] * C
    rhs = m[:, None] * v - np.einsum("pij,pj->pi", mC, xbar)
    both = scatter(sf, np.concatenate([rhs, mC.reshape(-1, 4)], axis=1))
    ref = both[:, :2] + np.einsum("aij,aj->ai", both[:, 2:].reshape(-1, 2, 2), state.nodes)
    scale = scatter(sf, m[:, None] * (np.abs(v) + np.einsum(
        "pij,pj->pi", np.abs(C), np.abs(xbar) + 1.0)))
    l_a = transfer.momentum(sf, state)
    assert np.all(np.abs(l_a - ref) <= 64 * eps * scale)
    np.testing.assert_allclose(l_a.sum(axis=0), m @ v, rtol=0,
                               atol=64 * eps * float(np.sum(m[:, None] * np.abs(v))))
    # transfer heat against its formula (a made-up pair of nodal velocities)
    rng = np.random.default_rng(1)
    v_old = rng.standard_normal(state.nodes.shape)
    v_new = v_old + 0.01 * rng.standard_normal(state.nodes.shape)
    vel = interpolate(sf, v_new)
    e = np.full(m.shape, 1.0)
    heat = transfer.transfer_heat(state, m, v_old, v_new, vel, e, 1e6)
    x = state.nodes - state.nodes.mean(axis=0)
    got = interpolate(sf, np.concatenate([v_old, v_new, np.sum(v_old**2, 1)[:, None],
                                          np.sum(v_new**2, 1)[:, None], x,
                                          (v_old[:, :, None] * x[:, None, :]).reshape(-1, 4)],
                                         axis=1))
    w_old, w_new, s_old, s_new = got[:, :2], got[:, 2:4], got[:, 4], got[:, 5]
    M, xb = got[:, 8:].reshape(-1, 2, 2), got[:, 6:8]
    c = (m @ vel) / m.sum()
    lost = (np.sum(v * (v - 2 * w_old), 1) + s_old
            - 2 * np.sum(C * (M - w_old[:, :, None] * xb[:, None, :]), axis=(1, 2))
            + s_new - np.sum(vel**2, 1) - 2 * ((w_new - vel) @ c))
    big = (np.sum(v**2 + 2 * np.abs(v * w_old), 1) + s_old + s_new + np.sum(vel**2, 1)
           + 2 * np.sum(np.abs(C) * (np.abs(M) + np.abs(w_old[:, :, None] * xb[:, None, :])),
                        axis=(1, 2)) + 2 * (np.abs(w_new - vel) @ np.abs(c)))
    assert np.all(np.abs(heat - 0.5 * lost) <= 64 * eps * 0.5 * big)
