"""Tests of the dislocation solver (monge.solvers.dislocations) and the line transport
(monge.core.lines).

Independent references: exact affine maps (translation, rotation, dilation) applied to the
lines directly, the core push-forward (transport.deformation_gradient + push_line), the
reference loop self-force of monge.verification.dislocations (quadrature of the continuous
loop), the Hirth & Lothe line-tension estimate of the Frank-Read activation stress, and the loop
energy by quadrature.  No expected number comes from the solver's own output.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re

import numpy as np
import pytest

import monge.solvers.dislocations as dd
from monge.case import load_case
from monge.case.dislocations import DislocationMaterial
from monge.cli import main as cli_main
from monge.core import lines as lt
from monge.core.transport import deformation_gradient, push_line
from monge.driver import run
from monge.errors import CaseError, NumericalError
from monge.solvers.dislocations.energies import applied_work, configuration_energy
from monge.solvers.dislocations.glide import glide_normals
from monge.solvers.dislocations.kinetics import minimise_step
from monge.verification import dislocations as vd

EXAMPLES = ["glide_loop_expansion", "glide_loop_long", "prismatic_loop_energy", "bcc_grain",
            "frank_read_source", "glide_loops_coalesce", "bcc_grain_line_free",
            "dipole_annihilation", "frank_read_emission"]
MAT = {"shear_modulus": 1.0, "poisson_ratio": 0.3, "core_radius": 1.0, "drag": 1.0}


def glide_case(radius=10.0, n=128, sigma13=0.0, dt=0.5, **transport):
    """A glide loop on z = 0; the line-based scheme unless ``transport`` names another (this
    file's references were measured on it; the line-free ones are in test_line_free.py)."""
    transport = {"scheme": "line-based", **transport}
    return {"problem": "dislocations", "name": "t", "material": dict(MAT),
            "loops": [{"kind": "glide", "radius": radius, "center": [0.0, 0.0, 0.0],
                       "normal": [0.0, 0.0, 1.0], "burgers": [1.0, 0.0, 0.0],
                       "monopoles": n}],
            "loading": {"stress": [0.0, 0.0, 0.0, 0.0, sigma13, 0.0]},
            "transport": transport, "time": {"end": 1.0, "dt": dt},
            "output": {"vtk": False, "plot": False}}


def wavy_loop(n=120):
    """A closed, non-planar, unevenly spaced loop (line elements = central half chords)."""
    th = 2 * np.pi * np.arange(n) / n + 0.2 * np.sin(2 * np.pi * np.arange(n) / n)
    x = np.stack([12 * np.cos(th), 8 * np.sin(th), 0.5 * np.sin(3 * th)], axis=1)
    xi = 0.5 * (np.roll(x, -1, 0) - np.roll(x, 1, 0))
    return x, np.tile([1.0, 0.0, 0.0], (n, 1)), xi


def rotation(axis, angle):
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def loop_radius(st):
    """Radius of the circle with the loop's slipped area, |1/2 sum x x xi|."""
    return math.sqrt(0.5 * np.linalg.norm(np.cross(st.x, st.xi).sum(axis=0)) / math.pi)


def content_roundoff(*lines):
    """Round-off bound of the Burgers content sum_a b_a (x) xi_a of each (b, xi), summed: a
    floating-point sum of n terms is off by at most gamma_n sum |terms|, gamma_n = n u/(1 - n u)
    (Higham, Accuracy and Stability of Numerical Algorithms, 2nd ed., §4.2), whatever the
    order (BLAS kernel, SIMD width, FMA)."""
    return sum(vd.content_roundoff(b, xi) for b, xi in lines)


# ---------------------------------------------------------------------------------------------
# transport
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("shape", ["lme", "gaussian"])
@pytest.mark.parametrize("spacing", [0.0, 2.5])
def test_transport_is_exact_for_translation_rotation_dilation(shape, spacing):
    x, b, xi = wavy_loop()
    nodes = np.flatnonzero(lt.select_nodes(x, xi, b, spacing))
    st = lt.line_stencil(x, b, xi, nodes=nodes, shape=shape)
    xn = x[nodes]
    # Exact up to the stencil's consistency residuals: for u = (A - I) x_n + t,
    #   xi' - A xi = (A - I)(W x_n - xi) + (W 1) t,
    #   x' - (A x + t) = (A - I)(N x_n - x) + (N 1 - 1) t,
    # to the round-off of the sums.  The closure meets its conditions to the precision its
    # refinement reaches: ~1e-14 for spacing 2.5, but when every monopole is a node (spacing
    # 0) its scaled system has a condition number ~1e12 and the refinement stalls at a
    # defect of 2e-11 to 6e-11 depending on the CPU's rounding (measured with and without
    # AVX2/FMA), so a fixed bound (1e-10 on xi, 5x above it) was not machine-independent.
    u_ = np.finfo(float).eps / 2
    W, N = st.W, st.N
    r1, r0 = W @ xn - xi, np.asarray(W.sum(axis=1)).ravel()
    q1, q0 = N @ xn - x, np.asarray(N.sum(axis=1)).ravel() - 1.0
    ell = float(np.linalg.norm(xi, axis=1).max())  # the line-element size
    # met to at least half the digits (the plain stencils miss them by ~1e-4)
    assert max(np.abs(r1).max() / ell, np.abs(r0).max(), np.abs(q1).max() / ell,
               np.abs(q0).max()) < math.sqrt(u_)
    k = int(np.diff(W.indptr).max()) + 6
    gam = k * u_ / (1 - k * u_)  # a sum of k terms is off by gamma_k sum |terms|, any order
    Q = rotation([1.0, 2.0, 0.5], 0.7)
    for A, t in ((np.eye(3), [3.0, -1.0, 2.0]), (Q, [0.0, 0.0, 0.0]),
                 (1.3 * np.eye(3), [0.5, 0.0, 0.0])):
        u = xn @ A.T + t - xn
        x1, xi1 = lt.push_forward(st, x, xi, u)
        # the push-forward is the core's (transport.deformation_gradient + push_line) ...
        np.testing.assert_array_equal(xi1, push_line(xi, deformation_gradient(st.sf, u)))
        # ... and exact: lines map to the image lines, up to the residuals above, to the
        # round-off of the sums (in the push-forward, the image and the residuals)
        AI = A - np.eye(3)
        mag = np.abs(u).max() + np.abs(AI).sum(axis=1).max() * np.abs(xn).max() + np.abs(t).max()
        a_sum = np.abs(A).sum(axis=1).max() + 1.0
        for got, want, pred, M, y in ((xi1, xi @ A.T, r1 @ AI.T + r0[:, None] * t, W, xi),
                                      (x1, x @ A.T + t, q1 @ AI.T + q0[:, None] * t, N, x)):
            rnd = 2 * gam * (abs(M) @ np.full(len(xn), mag) + a_sum * np.abs(y).max(axis=1)
                             + mag)
            assert np.all(np.abs(got - want - pred).max(axis=1) <= rnd)


def test_uncorrected_stencils_are_not_exact():
    # the closure correction is what makes them exact (this test fails if it does nothing)
    x, b, xi = wavy_loop()
    Q = rotation([0.0, 0.0, 1.0], 0.5)
    errs = {}
    for shape in ("lme", "gaussian"):
        st = lt.line_stencil(x, b, xi, shape=shape, closure=False)
        _, xi1 = lt.push_forward(st, x, xi, x @ Q.T - x)
        errs[shape] = float(np.abs(xi1 - xi @ Q.T).max())
        assert np.abs(lt.closedness_residual(st, b)).max() > 1e-6
    assert errs["gaussian"] > 1e-3 and errs["lme"] > 1e-7


def test_weak_closedness_and_burgers_content_of_one_transport_step():
    x, b, xi = wavy_loop()
    st = lt.line_stencil(x, b, xi)
    assert np.abs(lt.closedness_residual(st, b)).max() < 1e-11
    rng = np.random.default_rng(3)
    u = 0.05 * rng.normal(size=(st.n, 3))  # any nodal motion
    _, xi1 = lt.push_forward(st, x, xi, u)
    np.testing.assert_allclose(b.T @ xi1, b.T @ xi, rtol=0, atol=1e-11)


def test_respacing_changes_the_energy_only_by_the_discretisation_error():
    # a circle at spacing 1.18 a re-spaced to ~0.6 a: the energy moves towards the exact loop
    # energy (quadrature reference plus core), by its discretisation error (measured 0.31%;
    # 0.30% off before, 0.017% after)
    model, _ = dd.init(load_case(glide_case(10.0, 128)))
    R = 12.0
    x, b, xi = lt.circular_loop([0, 0, 0], [0, 0, 1], R, [1.0, 0, 0], 64)
    x2, b2, xi2, _, n = lt.respace(x, b, xi, {}, max_spacing=1.0, target=0.6)
    assert n == 1 and x2.shape[0] == 120
    # the content is conserved to round-off: both sums, and the correction of the new chords
    # by (old sum - new sum)/n, which costs as much again (was atol 1e-13: measured 3.5e-14,
    # bound 3e-12)
    np.testing.assert_allclose(b2.T @ xi2, b.T @ xi, rtol=0,
                               atol=2 * content_roundoff((b, xi), (b2, xi2)))
    e0, e1 = (sum(configuration_energy(model, *c)[:2]) for c in ((x, b, xi), (x2, b2, xi2)))
    ref = (vd.loop_energy_quadrature(R, [1.0, 0, 0], [0, 0, 1], 1.0, 0.3, 1.0)
           + DislocationMaterial(**MAT).core_energy * 2 * math.pi * R)
    assert abs(e1 - e0) / e0 < 5e-3
    assert abs(e1 - ref) < 0.1 * abs(e0 - ref)


def test_respacing_leaves_a_line_whose_curve_cannot_carry_its_content():
    """A cycle whose line elements do not sum to the chords of the curve through its centres
    (its order misread: two monopoles 1.3 long on a curve 0.08 long next to a pin, in the
    Frank-Read example at t = 5 268) is not re-spaced: the common correction would make every
    new chord the same vector, stacked on one spot, and the minimiser then failed at every
    step size (docs/dislocations.md "Repeated emission").  A loop whose lengths vary but whose
    content closes is re-spaced."""
    from monge.core.lines.respace import MAX_CORRECTION

    x, b, xi = lt.circular_loop([0, 0, 0], [0, 0, 1], 3.0, [1.0, 0, 0], 12)
    uneven = xi.copy()
    uneven[::2] *= 3.0  # alternate lengths: sum xi is still 0, the curve carries it
    x2, _, xi2, _, n = lt.respace(x, b, uneven, {}, max_spacing=10.0, target=0.6)
    assert n == 1 and x2.shape[0] > x.shape[0]
    # every line element turned by a common in-plane vector (0.6 of its length): the order
    # still reads one loop of 12, whose content sum xi is 12 v against a closed curve
    skewed = xi + np.array([0.6 * np.linalg.norm(xi[0]), 0.0, 0.0])
    skewed[::2] *= 2.0  # lengths uneven enough to ask for a re-spacing
    found, _ = lt.cycles(lt.line_order(x, skewed, b))
    assert [c.size for c in found] == [12]
    assert np.linalg.norm(skewed.sum(axis=0)) > MAX_CORRECTION * 2 * math.pi * 3.0
    x3, b3, xi3, _, n = lt.respace(x, b, skewed, {}, max_spacing=10.0, target=0.6)
    assert n == 0
    assert np.array_equal(x3, x) and np.array_equal(xi3, skewed) and np.array_equal(b3, b)


def test_line_transport_takes_any_multiplicity_a_scalar_flux_line():
    """monge.core.lines knows nothing of dislocations: a loop carrying a scalar flux (a field
    line, b of shape (M, 1)) is transported, kept closed and re-spaced like a Burgers loop,
    and its content flux (x) xi is conserved."""
    x, b3, xi = wavy_loop()
    flux = np.full((x.shape[0], 1), 2.5)
    st = lt.line_stencil(x, flux, xi)
    st3 = lt.line_stencil(x, b3, xi)
    np.testing.assert_array_equal(st.W.toarray(), st3.W.toarray())  # b is only a label here
    assert np.abs(lt.closedness_residual(st, flux)).max() < 1e-11
    u = 0.05 * np.random.default_rng(4).normal(size=(st.n, 3))
    _, xi1 = lt.push_forward(st, x, xi, u)
    np.testing.assert_allclose(flux.T @ xi1, flux.T @ xi, rtol=0, atol=1e-11)
    xc, fc, xic = lt.circular_loop([0, 0, 0], [0, 0, 1], 10.0, 2.5, 40)
    assert fc.shape == (40, 1)
    x2, f2, xi2, _, n = lt.respace(xc, fc, xic, {}, max_spacing=1.0, target=0.6)
    assert n == 1 and f2.shape == (x2.shape[0], 1) and np.all(f2 == 2.5)
    np.testing.assert_allclose(f2.T @ xi2, fc.T @ xic, rtol=0, atol=1e-12)


def test_remesh_conserves_burgers_content_and_applied_work():
    x, b, xi = lt.circular_loop([1.0, 2.0, 0.0], [0, 0, 1], 6.0, [1.0, 0, 0], 24)  # spacing 1.57
    sig = np.array([[0.3, 0.1, 0.2], [0.1, -0.2, 0.05], [0.2, 0.05, 0.1]])
    x2, b2, xi2, _, stats = lt.remesh(x, b, xi, {}, max_spacing=1.0, min_spacing=0.3)
    assert stats.splits == 24 and np.all(np.linalg.norm(xi2, axis=1) <= 1.0)
    # splits halve line elements: the content changes by the round-off of the two sums only
    # (was atol 1e-14: measured 2.2e-15, bound 3e-13)
    np.testing.assert_allclose(b2.T @ xi2, b.T @ xi, rtol=0,
                               atol=content_roundoff((b, xi), (b2, xi2)))
    assert applied_work(x2, b2, xi2, sig) == pytest.approx(applied_work(x, b, xi, sig),
                                                             rel=1e-13)
    x3, b3, xi3, _, stats = lt.remesh(x2, b2, 0.2 * xi2, {}, max_spacing=1.0, min_spacing=0.3)
    assert stats.merges > 0 and x3.shape[0] < x2.shape[0]
    # merges add line elements (one more rounding each; was atol 1e-14: measured 2.2e-16,
    # bound 1.2e-13)
    np.testing.assert_allclose(b3.T @ xi3, 0.2 * b2.T @ xi2, rtol=0,
                               atol=2 * content_roundoff((b2, 0.2 * xi2), (b3, xi3)))
    assert np.array_equal(np.unique(b3, axis=0), np.unique(b, axis=0))


# ---------------------------------------------------------------------------------------------
# dynamics
# ---------------------------------------------------------------------------------------------
def test_glide_loop_grows_at_mobility_times_resolved_shear_plus_self_force():
    R0 = 10.0
    core = DislocationMaterial(**MAT).core_energy

    def f_self(R):  # per unit length: elastic (quadrature reference) + core energy c mu b^2
        return vd.loop_self_force_reference(R, [1.0, 0, 0], [0, 0, 1], 1.0, 0.3, 1.0) - core / R

    tau_c = -f_self(R0)
    rates = {}
    for fac in (0.8, 1.2, 3.0):
        tau = fac * tau_c
        # circular_loop runs counter-clockwise about +z: sigma_13 = -tau resolves +tau b
        # outwards on it
        model, st = dd.init(load_case(glide_case(R0, 128, -tau, 0.5)))
        for _ in range(4):
            st = dd.step(model, st, 0.5)
        R = loop_radius(st)
        rate = (R - R0) / st.t
        want = tau + f_self(0.5 * (R + R0))  # M = 1/B = 1
        rates[fac] = rate
        assert rate == pytest.approx(want, rel=1e-2, abs=2e-4 * tau_c), fac
    assert rates[0.8] < 0 < rates[1.2]  # below the critical stress it shrinks, above it grows


def test_unloaded_loop_closedness_burgers_vector_and_energy_during_a_run():
    # shrinking under its line tension, with remeshing (merges) on
    model, st = dd.init(load_case(glide_case(6.0, 64, 0.0, 2.0)))
    b0 = np.unique(st.b, axis=0)
    energies = [st.energy]
    merged = False
    for _ in range(22):
        st = dd.step(model, st, 2.0)
        d = dd.diagnostics(model, st)
        assert d["closedness_residual"] < 1e-12
        assert d["burgers_content_drift"] < 1e-12
        assert np.array_equal(np.unique(st.b, axis=0), b0)  # b never changes, exactly
        energies.append(st.energy)
        merged = merged or d["merges"] > 0
    assert merged
    assert np.all(np.diff(energies) < 0)  # gradient flow: the energy decreases


def test_energy_decreases_monotonically_without_remeshing():
    model, st = dd.init(load_case(glide_case(6.0, 64, 0.0, 2.0, remesh=False)))
    e = [st.energy]
    for _ in range(10):
        st = dd.step(model, st, 2.0)
        e.append(st.energy)
    assert np.all(np.diff(e) < 0)
    assert st.x.shape[0] == 64


def test_screw_monopoles_take_the_slip_plane_of_largest_resolved_shear():
    b = np.array([-1.0, 1.0, 1.0]) / math.sqrt(3.0)
    case = {"problem": "dislocations", "material": dict(MAT),
            "loops": [{"kind": "glide", "radius": 8.0, "normal": [0.0, -1.0, 1.0],
                       "burgers": b.tolist(), "monopoles": 64}],
            "loading": {"stress": [0.5, 0.0, -0.5, 0.0, 0.0, 0.0]},  # n.sigma.b: (101) wins
            "crystal": {"slip_systems": "bcc-110"}, "time": {"end": 0}}
    model, st = dd.init(load_case(case))
    normals, switched = glide_normals(model, st.x, st.b, st.xi, st.normals)
    t = st.xi / np.linalg.norm(st.xi, axis=1)[:, None]
    screw = np.linalg.norm(np.cross(t, b), axis=1) < math.sin(math.radians(5.0))
    assert switched == screw.sum() > 0
    want = np.array([1.0, 0.0, 1.0]) / math.sqrt(2.0)
    np.testing.assert_allclose(np.abs(normals[screw] @ want), 1.0, atol=1e-12)
    np.testing.assert_allclose(normals[~screw] @ b, 0.0, atol=1e-12)


def test_minimiser_failure_is_a_numerical_error(tmp_path, capsys):
    case = glide_case(10.0, 128, -0.2, 20.0)
    case["solver"] = {"max_iter": 1, "rtol": 1e-10}
    model, st = dd.init(load_case(case))
    # one L-BFGS-B iteration per restart cannot reduce |grad F| by 1e5 (it stops at ~2e-5 of
    # its initial value, far above round-off): a structural failure
    with pytest.raises(NumericalError, match="incremental minimisation .* failed") as err:
        minimise_step(model, st, st.normals, 20.0)
    # F is a difference of energies known to ~1e-15 |E0| only (the pair sums' round-off,
    # which depends on the CPU's SIMD width and FMA), so the gradient reduction a line search
    # can certify is ~sqrt(1e-15 |E0|) / |grad F(0)|: with rtol = 1e-10 the stop is set by
    # round-off (measured 2.4e-8 on an AVX2 EPYC, where a fixed bound of 1e-8 failed).  The
    # minimiser reports that precision floor for this step (the same F(0) and grad F(0)
    # whatever max_iter); the converged ratio is bounded by it or by 10 rtol (its acceptance
    # test), not by a number from one machine's run.  "%.1e" rounds the floor by < 5 %.
    floor = 1.05 * float(re.search(r"precision floor ([0-9.e+-]+)\)", str(err.value)).group(1))
    case["solver"] = {"max_iter": 2000, "rtol": 1e-10}  # rtol below the floor
    model, st = dd.init(load_case(case))
    u, info = minimise_step(model, st, st.normals, 20.0)  # converges when allowed to
    assert info.gradient_ratio <= max(10 * 1e-10, floor)
    # rtol well above the floor: L-BFGS-B stops at max |g_i| <= rtol / sqrt(n), so the 2-norm
    # ratio is <= rtol itself (the stopping test, not round-off)
    case["solver"] = {"max_iter": 2000, "rtol": 1e-5}
    model, st = dd.init(load_case(case))
    u, info = minimise_step(model, st, st.normals, 20.0)
    assert info.gradient_ratio <= 1e-5


def test_bcc_grain_keeps_burgers_content_and_closedness_at_round_off():
    """The three loops of the BCC grain share one Burgers vector.  Their stencils used to
    take nodes of the other loops as they grew towards each other (weights up to 1.7%), and
    the closure, nearly singular through those weak links, stalled: the Burgers content
    drifted to 2.9e-9 over the example's 10 steps.  Now each line's stencil keeps to its own
    line, and the zero-sum conditions are restored to round-off (measured: drift 4e-15 to
    1.5e-14, relative closedness 1.3e-16 to 5e-16, depending on the CPU's rounding).

    Round-off is bounded here from the state, not by a number fitted to one run: the drift
    by the worst-case round-off of the content sums, gamma_n sum |b||xi| (the initial one,
    the current one, and one per step's push-forward), 7e-11 after 10 steps (the drift this
    test guards against was 2.9e-9); the column sums R_c = sum_a b_a W_ac, restored to
    round-off, by gamma_k sum_a |b_a||W_ac| twice (restoring and evaluating), ~2e-14."""
    data = load_case("examples/bcc_grain.toml").data
    model, st = dd.init(load_case(data))
    u = np.finfo(float).eps / 2
    initial = content_roundoff((st.b, st.xi))
    for k in range(1, 11):
        st = dd.step(model, st, 4.0)
        d = dd.diagnostics(model, st)
        assert d["burgers_content_drift"] <= initial + (1 + k) * content_roundoff((st.b, st.xi))
        W = st.stencil.W
        bn = np.linalg.norm(st.b, axis=1)
        kc = int(np.diff(W.tocsc().indptr).max())
        col = np.asarray(abs(W).T @ bn).ravel()  # sum_a |b_a| |W_ac| for every node c
        assert d["closedness_residual_relative"] <= 2 * kc * u / (1 - kc * u) * col.max() / bn.max()
        N = st.stencil.N.tocoo()
        assert np.all(st.line[N.row] == st.line[st.stencil.nodes[N.col]])  # no cross-loop links
    assert d["cross_slips"] > 0


# ---------------------------------------------------------------------------------------------
# Frank-Read source
# ---------------------------------------------------------------------------------------------
def _frank_read_energy(L, sagitta, spacing=0.5):
    """Elastic + core energy of the screw source bowed into a circular arc, and its area."""
    b = np.array([0.0, 1.0, 0.0])
    case = load_case({"problem": "dislocations", "material": dict(MAT),
                      "loops": [{"kind": "frank-read", "length": L, "normal": [0, 0, 1.0],
                                 "direction": [0, 1.0, 0], "burgers": b.tolist(),
                                 "monopoles": int(L / spacing)}], "time": {"end": 0}})
    model, st = dd.init(case)
    arms = st.pinned & (np.abs(np.abs(st.x[:, 1]) - L / 2) + np.abs(st.x[:, 2]) > 1.0)
    R = (sagitta**2 + (L / 2) ** 2) / (2 * sagitta)
    cx = sagitta - R
    th0, th1 = math.atan2(-L / 2, -cx), math.atan2(L / 2, -cx)
    n = int(round(R * abs(th1 - th0) / spacing))
    th = th0 + (th1 - th0) * (np.arange(n) + 0.5) / n
    xa = np.stack([cx + R * np.cos(th), R * np.sin(th), 0 * th], axis=1)
    xia = np.stack([-R * np.sin(th), R * np.cos(th), 0 * th], axis=1) * (th1 - th0) / n
    x = np.vstack([xa, st.x[arms]])
    xi = np.vstack([xia, st.xi[arms]])
    bb = np.tile(b, (x.shape[0], 1))
    e, ec, _ = configuration_energy(model, x, bb, xi)
    return e + ec, 0.5 * float(np.cross(xa, xia).sum(axis=0)[2])


def _frank_read_case(L: float, tau: float) -> dict:
    """A Frank–Read segment of length L on the (001) plane under the resolved shear τ."""
    return {"problem": "dislocations", "material": dict(MAT),
            "loops": [{"kind": "frank-read", "length": L, "normal": [0, 0, 1.0],
                       "direction": [0, 1.0, 0], "burgers": [0, 1.0, 0],
                       "monopoles": int(L / 0.75)}],
            "loading": {"stress": [0, 0, 0, -tau, 0, 0]},
            "transport": {"scheme": "line-based", "max_step": 1.0},
            "time": {"end": 1e9, "dt": 1.0}, "output": {"vtk": False, "plot": False}}


def _hirth_lothe_frank_read(L, nu=0.3, core=0.1, cos2=1.0):
    """Line-tension estimate of the Frank-Read activation stress (mu = b = a = 1): Hirth & Lothe,
    Theory of Dislocations (2nd ed. 1982) ch. 8, the segment bowed to the critical semicircle
    r = L/2, plus the line tension 2 c_core mu b / L of the core energy (the reference of
    monge.verification.dislocations).  cos2 = 1: a screw source."""
    return vd.frank_read_activation_stress(L, 1.0, nu, 1.0, 1.0, core, cos2)


def _frank_read_dynamics(L, factor, dt_max=60.0, max_steps=300):
    """Run a screw Frank-Read source of length L under factor x the line-tension estimate.

    The step follows the motion, dt = min(dt_max, 0.8 a / v_max) (the steps are implicit,
    but one of the size of the slowest relaxation time can jump the barrier).  Returns
    'bounded' once the source has come to rest (v_max < 3e-3 M tau b) short of the
    semicircle, 'activated' once it has bowed past 0.35 L and its speed, after going through
    a minimum (the bottleneck near the critical shape), has doubled: no equilibrium
    holds it.  Also the history (t, sagitta, v_max, slipped area), the model and the state."""
    tau = factor * _hirth_lothe_frank_read(L)
    case = _frank_read_case(L, tau)
    model, st = dd.init(load_case(case))
    vmax, vmin, history = tau, math.inf, []
    for _ in range(max_steps):
        st = dd.step(model, st, min(dt_max, 0.8 / vmax))
        free = ~st.pinned
        vmax = float(np.max(np.linalg.norm(st.velocity[free], axis=1)))
        vmin = min(vmin, vmax)
        sagitta = float(st.x[free, 0].max())
        area = 0.5 * float(np.cross(st.x[free], st.xi[free]).sum(axis=0)[2])
        history.append((st.t, sagitta, vmax, abs(area)))
        if sagitta > 0.35 * L and vmax > 2.0 * vmin:
            return "activated", history, model, st
        if vmax < 3e-3 * tau and sagitta < 0.5 * L:
            return "bounded", history, model, st
    return "undecided", history, model, st


@pytest.mark.slow  # about 50-90 s on two shared cores
def test_frank_read_source_activates_by_dynamics_near_the_line_tension_estimate():
    """Dynamic bracket of the activation stress, L = 40 a: loaded 5% below the line-tension
    estimate the source bows out to a stable equilibrium and stops; loaded 15% above it, it
    goes through the bottleneck near the critical shape and speeds up (no equilibrium holds
    it).  Finer runs put the threshold between 1.05 and 1.10 tau_HL (the static max
    dE/(b dA) over circular arcs: 1.08 tau_HL).  The run past the semicircle is
    test_frank_read_source_runs_past_the_semicircle_and_wraps_round_its_pins."""
    L = 40.0
    low, hist, model, st = _frank_read_dynamics(L, 0.95)
    assert low == "bounded"
    t, h, v, area = hist[-1]
    assert 0.15 * L < h < 0.35 * L and area < math.pi * L**2 / 8  # bowed, well short
    speeds = [e[2] for e in hist]
    assert max(speeds[len(speeds) // 4:]) < 0.5 * speeds[0]  # it slows down and stops
    d = dd.diagnostics(model, st)
    assert d["burgers_content_drift"] < 1e-10 and d["closedness_residual"] < 1e-10
    t_rest, h_rest = t, h
    high, hist, model, st = _frank_read_dynamics(L, 1.15)
    assert high == "activated"
    t, h, v, area = hist[-1]
    assert h > h_rest + 0.1 * L and t < t_rest  # farther out, and still going, sooner
    d = dd.diagnostics(model, st)
    assert d["burgers_content_drift"] < 1e-10 and d["closedness_residual"] < 1e-10
    succ = lt.line_order(st.x, st.xi, st.b, st.line, st.pinned)
    assert len(lt.cycles(succ)[0]) == 1  # still one well-resolved line


@pytest.mark.slow  # about 50-90 s on two shared cores
def test_frank_read_source_runs_past_the_semicircle_and_wraps_round_its_pins():
    """Loaded at 1.4 tau_HL (L = 40 a) the source bows past the semicircle (largest distance
    from the segment above L/2, swept area above pi L^2 / 8, both still growing) and the line
    wraps round its pins (the free line next to each pin points back past the normal of the
    segment: it has turned by more than 90 degrees there), while the Burgers content and the
    weak closedness stay at round-off and the line stays one recoverable cycle.  This used to
    fail soon after the semicircle: next to a pin a monopole's line element turned by up to
    80 degrees in one step (the linear push-forward cannot rotate that far), the line could
    no longer be recovered, and the run tangled; transport.max_turn now cuts such steps."""
    L = 40.0
    tau = 1.4 * _hirth_lothe_frank_read(L)
    case = _frank_read_case(L, tau)
    model, st = dd.init(load_case(case))
    pins = np.flatnonzero(st.pinned & (np.abs(st.x[:, 2]) < 1e-12))  # the two pins
    assert pins.size == 2
    vmax, hist = tau, []
    for _ in range(80):
        st = dd.step(model, st, min(60.0, 0.8 / vmax))
        free = ~st.pinned
        vmax = float(np.max(np.linalg.norm(st.velocity[free], axis=1)))
        area = abs(0.5 * float(np.cross(st.x[free], st.xi[free]).sum(axis=0)[2]))
        hist.append((float(st.x[free, 0].max()), area))
        d = dd.diagnostics(model, st)
        assert np.all(np.isfinite(st.x)) and np.all(np.isfinite(st.xi))
        assert d["burgers_content_drift"] < 1e-13 * d["line_length"]
        assert d["closedness_residual"] < 1e-13
        if hist[-1][0] > 0.75 * L:
            break
    h, area = hist[-1]
    assert h > 0.75 * L and area > 2.0 * math.pi * L**2 / 8  # well past the semicircle
    past = [e for e in hist if e[0] > 0.5 * L]
    assert len(past) >= 5 and np.all(np.diff(past, axis=0) > 0)  # and still going
    succ = lt.line_order(st.x, st.xi, st.b, st.line, st.pinned)
    assert len(lt.cycles(succ)[0]) == 1  # one well-resolved line
    free = np.flatnonzero(~st.pinned)
    pins = np.flatnonzero(st.pinned & (np.abs(st.x[:, 2]) < 1e-12))  # (re-spacing renumbers)
    assert pins.size == 2
    for p in pins:  # the free line next to each pin has turned past 90 degrees
        a = free[np.argmin(np.linalg.norm(st.x[free] - st.x[p], axis=1))]
        assert float(st.xi[a] @ st.xi[p]) < 0
    d = dd.diagnostics(model, st)
    assert d["respaced"] > 5 and d["splits"] == 0 and d["stencil_fallbacks"] == 0
    # each re-spacing changes the energy (elastic + core) by less than 1% (measured: 0.60%
    # at most, the re-spacings next to the pins, where the line elements had drifted off the
    # line through the positions)
    assert d["respace_energy_change"] < 1e-2


def test_frank_read_activation_stress_matches_line_tension_estimate():
    """The source bows out while tau b = dE/dA has a solution on the family of arcs through
    the pins; tau_c = max dE/(b dA) is the activation stress.  Reference: Hirth & Lothe,
    Theory of Dislocations (2nd ed. 1982) ch. 8, the bowed segment at the critical radius
    r = L/2, with the line tension of the core energy added (c_core mu b^2 per length)."""
    L, nu = 60.0, 0.3
    core = DislocationMaterial(**MAT).core_energy
    taus = []
    for f in np.linspace(0.3, 0.6, 7):
        d = 0.01 * L
        e1, a1 = _frank_read_energy(L, f * L - d)
        e2, a2 = _frank_read_energy(L, f * L + d)
        taus.append((e2 - e1) / (a2 - a1))
    tau_c = max(taus)
    assert taus.index(tau_c) not in (0, len(taus) - 1)  # an interior maximum (near h = L/2)
    hl = _hirth_lothe_frank_read(L, nu, core)
    assert tau_c == pytest.approx(hl, rel=0.10)


def test_frank_read_source_moves_between_fixed_pins():
    data = load_case("examples/frank_read_source.toml").data
    model, st = dd.init(load_case(data))
    pins = st.x[st.pinned].copy()
    for _ in range(6):
        st = dd.step(model, st, 4.0)
    np.testing.assert_array_equal(st.x[st.pinned], pins)  # pinned monopoles stay, exactly
    free = st.x[~st.pinned]
    assert np.all(free[:, 0] > 0) and np.allclose(free[:, 2], 0.0, atol=1e-12)  # glides


# ---------------------------------------------------------------------------------------------
# cases, CLI and examples
# ---------------------------------------------------------------------------------------------
def test_cli_energy_only_writes_summary(tmp_path):
    assert cli_main(["run", "examples/prismatic_loop_energy.toml", "--out", str(tmp_path),
                     "--quiet"]) == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    ref = vd.loop_energy_quadrature(20.0, [0, 0, 1.0], [0, 0, 1], 1.0, 0.3, 1.0)
    assert s["steps"] == 0 and s["status"] == "completed"
    assert s["elastic_energy_initial"] == pytest.approx(ref, rel=1e-3)
    core = DislocationMaterial(**MAT).core_energy * 2 * math.pi * 20.0
    assert s["energy_initial"] == pytest.approx(s["elastic_energy_final"] + core, rel=1e-3)
    assert s["energy_final"] == s["energy_initial"]
    assert s["energy_history"] == [[0.0, s["energy_initial"]]]


@pytest.mark.parametrize("override, key", [
    ("material.drag_coefficient=1", "material.drag_coefficient"),
    ("material.poisson_ratio=0.7", "material.poisson_ratio"),
    ("loops.0.kind=\"spiral\"", "loops.0.kind"),
    ("loops.0.burgers=[1, 0, 0]", "loops.0.burgers"),
    ("loops.0.monopoles=40", "loops.0.monopoles"),
    ("loading.stress=[1, 2, 3]", "loading.stress"),
    ("crystal.slip_systems=\"fcc\"", "crystal.slip_systems"),
    ("transport.shape=\"rbf\"", "transport.shape"),
    ("time.end=5", "time.dt"),
    ("dim=2", "dim"),
])
def test_bad_keys_are_case_errors_naming_the_key(override, key, tmp_path, capsys):
    with pytest.raises(CaseError) as err:
        load_case("examples/prismatic_loop_energy.toml", [override])
    assert err.value.key == key
    code = cli_main(["run", "examples/prismatic_loop_energy.toml", "--set", override, "--out",
                     str(tmp_path), "--quiet"])
    assert code == 2 and key in capsys.readouterr().err


def test_model_is_frozen_and_the_energy_history_is_in_the_state():
    """The model never changes during a run; what the steps do (totals, the energy after each
    step) is in the state, and an earlier state is left as it was."""
    model, st0 = dd.init(load_case(glide_case(6.0, 64, 0.0, 2.0)))
    with pytest.raises(dataclasses.FrozenInstanceError):
        model.initial = None
    st1 = dd.step(model, st0, 2.0)
    st2 = dd.step(model, st1, 2.0)
    assert [h.step for h in st2.energy_history] == [0, 1, 2]
    assert len(st0.energy_history) == 1 and len(st1.energy_history) == 2
    assert st2.energy_history[-1].energy == st2.energy
    assert st2.energy_history[1] == st1.energy_history[1]
    assert st0.totals.iterations == 0 < st1.totals.iterations < st2.totals.iterations
    s = dd.summary_fields(model, st2, [])
    assert s["energy_history"] == [[h.time, h.energy] for h in st2.energy_history]
    assert s["energy_initial"] == st0.energy


def test_dislocation_cases_have_no_convergence_reference():
    case = load_case(glide_case())
    with pytest.raises(CaseError) as err:
        vd.metrics(case)
    assert err.value.key == "reference"
    model, st = dd.init(case)
    assert vd.errors(case, model, st) == {}


def test_explicit_slip_systems_are_validated():
    case = glide_case()
    case["crystal"] = {"slip_systems": [[[0, -1, 1], [-1, 1, 1]], [[1, 0, 1], [1, 1, 1]]]}
    with pytest.raises(CaseError, match=r"crystal.slip_systems\[1\]"):
        load_case(case)
    case["crystal"] = {"slip_systems": [[[0, -1, 1], [-1, 1, 1]]]}
    assert len(load_case(case).crystal.systems) == 1


@pytest.mark.parametrize("name", EXAMPLES)
def test_examples_run(name, tmp_path):
    case = load_case(f"examples/{name}.toml", ["time.end=0" if name == "prismatic_loop_energy"
                                                else "time.end=8"])
    s = run(case.data, out=tmp_path)
    assert s["status"] == "completed"
    # the worst-case round-off of the content sums (initial, final and one per step's
    # push-forward), gamma_n |b| L from the snapshots; was 1e-12, 18x above one run's 5.7e-14
    def roundoff(d):
        b = max(np.linalg.norm(v) for v in d["burgers_vectors"])
        return vd.gamma_n(d["monopoles"]) * b * d["line_length"]

    hist = [*s["history"], s["final"]]
    assert s["final"]["burgers_content_drift"] <= (roundoff(hist[0]) + (1 + s["steps"])
                                                   * max(roundoff(d) for d in hist))
    assert s["final"]["closedness_residual"] < 1e-12
    assert (tmp_path / f"{name}.png").is_file() and (tmp_path / f"{name}.pvd").is_file()
    assert len(s["energy_history"]) == s["steps"] + 1


@pytest.mark.parametrize("scheme", ["line-based", "line-free"])
def test_a_loop_that_collapses_mid_run_leaves_an_empty_configuration(tmp_path, scheme):
    """A glide loop of R = 2.5 a without stress shrinks under its line tension, is removed when
    it falls below the collapse radius, and the run goes on to its end with nothing left: zero
    monopoles, zero Burgers content, and an empty last snapshot that reads back (before, the
    step after the removal failed on the empty arrays)."""
    from monge import run
    from monge.output import read_vtu

    data = glide_case(radius=2.5, n=32, dt=1.0, scheme=scheme)
    data["time"]["end"] = 30.0
    data["output"] = {"every": 10, "vtk": True, "plot": False}
    res = run(data, out=tmp_path / scheme)
    assert res["status"] == "completed" and res["steps"] == 30
    fin = res["final"]
    assert fin["monopoles"] == 0 and fin["removed"] >= 1
    assert np.all(np.asarray(fin["burgers_content"]) == 0.0)
    x, fields = read_vtu(tmp_path / scheme / f"{res['name']}_3.vtu")
    assert x.shape == (0, 3) and fields["line_element"].shape == (0, 3)


def test_a_step_that_needs_more_substeps_than_allowed_stops_with_a_numerical_error(
        monkeypatch):
    """A dt far above what transport.max_step allows is cut into substeps; past MAX_SUBSTEPS
    in one step it is a NumericalError naming time.dt (exit 3), not hours inside one step."""
    import importlib

    from monge.errors import NumericalError

    step_mod = importlib.import_module("monge.solvers.dislocations.step")

    monkeypatch.setattr(step_mod, "MAX_SUBSTEPS", 3)
    model, state = dd.init(load_case(glide_case(sigma13=0.1, dt=1000.0)))
    with pytest.raises(NumericalError, match=r"more than 3 substeps .*reduce time\.dt"):
        dd.step(model, state, 1000.0)


def test_substeps_grow_again_after_a_cut(monkeypatch):
    """What cut a step (a bridge across an opening cusp) is often gone after one substep: the
    increment doubles after each accepted substep, up to what is left of dt, instead of
    covering the rest of dt at the smallest size (520 substeps for one step of 4 after a
    line-free pinch-off).  An increment 64 times too big at h = 4 is cut to 0.1 of it
    (the factor's floor), then 0.4 + 0.8 + 1.6 + 1.2 cover dt."""
    import importlib

    stp = importlib.import_module("monge.solvers.dislocations.step")
    model, st = dd.init(load_case(glide_case()))
    tried = []

    def increment(model, st, h):
        tried.append(h)
        return 64.0 if len(tried) == 1 else stp.Increment(st.x, st.xi, st.normals, 1, 0)

    monkeypatch.setattr(stp, "increment", increment)
    monkeypatch.setattr(stp, "_accept", lambda model, st, inc, h, substep: st)
    stp._advance(model, st, 4.0)
    np.testing.assert_allclose(tried, [4.0, 0.4, 0.8, 1.6, 1.2], rtol=1e-12)
