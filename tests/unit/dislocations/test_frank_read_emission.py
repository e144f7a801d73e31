"""A Frank-Read source that emits loops: inert arms, reconnection in the line-based scheme,
and line order across the cusps that a reconnection leaves (docs/dislocations.md "Frank-Read
source", "Emission").

Every assertion is an invariant (content, closedness at round-off), a topology the
mechanism fixes (one emitted loop round the re-formed source), or an analytic time (the
dipole's t*)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import monge.solvers.dislocations as dd
from monge.case import load_case
from monge.core.lines import cycles, line_order
from monge.driver import run
from monge.errors import CaseError
from monge.verification import dislocations as vd
from monge.verification.dislocations import content_roundoff

MAT = {"shear_modulus": 1.0, "poisson_ratio": 0.3, "core_radius": 1.0, "drag": 1.0}


def _source(L: float, tau: float, **extra) -> dict:
    """A screw Frank-Read segment of length L on (001) under the resolved shear tau."""
    loop = {"kind": "frank-read", "length": L, "normal": [0, 0, 1.0], "direction": [0, 1.0, 0],
            "burgers": [0, 1.0, 0], "monopoles": int(L / 0.75), **extra.pop("loop", {})}
    case = {"problem": "dislocations", "material": dict(MAT), "loops": [loop],
            "loading": {"stress": [0, 0, 0, -tau, 0, 0]},
            "transport": {"max_step": 1.0, **extra.pop("transport", {})},
            "time": {"end": 1e9, "dt": 1.0}, "output": {"vtk": False, "plot": False}}
    return case


def _tau_hl(L: float) -> float:
    """Hirth & Lothe's line-tension activation stress of a screw source (mu = b = a = 1)."""
    return vd.frank_read_activation_stress(L, 1.0, 0.3, 1.0, 1.0, 0.1, 1.0)


def test_inert_arms_close_the_current_but_take_no_part_in_the_elastic_energy():
    """With ``arms = "inert"`` the elastic energy is the pair sum over the source and its pins
    alone (the arms and the return side still close the current: content zero, one cycle),
    and it differs from the sum with the arms (their stress on the source is real there)."""
    L = 20.0
    model, st = dd.init(load_case(_source(L, 0.0, loop={"arms": "inert"})))
    m2, elastic = dd.init(load_case(_source(L, 0.0)))
    assert np.array_equal(st.x, elastic.x) and np.array_equal(st.pinned, elastic.pinned)
    inert = st.inert
    assert inert.any() and np.all(st.pinned[inert])
    assert not elastic.inert.any()
    # the source with its two pins: everything in the glide plane
    assert np.array_equal(~inert, np.abs(st.x[:, 2]) < 1e-12)
    own = model.kernel.energy(st.x[~inert], st.b[~inert], st.xi[~inert], model.params)
    assert st.elastic == own
    assert abs(elastic.elastic - own) > 0.1 * abs(own)
    assert np.abs(st.b.T @ st.xi).max() <= content_roundoff(st.b, st.xi)
    assert len(cycles(line_order(st.x, st.xi, st.b, st.line, st.pinned))[0]) == 1
    d = dd.diagnostics(model, st)
    assert d["closedness_residual"] < 1e-13


def test_arms_of_a_source_are_elastic_or_inert():
    with pytest.raises(CaseError, match=r"loops\.0\.arms"):
        load_case(_source(20.0, 0.0, loop={"arms": "virtual"}))


def test_line_order_follows_a_cusp():
    """A closed line with a corner sharper than the strict pass follows (a thin triangle, its
    apex turning the line by 160 degrees, as a reconnection leaves it): one cycle through
    every monopole, where before the apex's two neighbours stayed unlinked."""
    apex, half = np.array([0.0, 0.0, 0.0]), math.radians(10.0)
    far = 20.0
    p1 = apex + far * np.array([math.cos(half), math.sin(half), 0.0])
    p2 = apex + far * np.array([math.cos(half), -math.sin(half), 0.0])
    xs, xis = [], []
    for a, c in ((apex, p1), (p1, p2), (p2, apex)):
        n = max(2, int(np.linalg.norm(c - a) / 0.6))
        s = (np.arange(n) + 0.5) / n
        xs.append(a + s[:, None] * (c - a))
        xis.append(np.tile((c - a) / n, (n, 1)))
    x, xi = np.vstack(xs), np.vstack(xis)
    b = np.tile([1.0, 0.0, 0.0], (x.shape[0], 1))
    succ = line_order(x, xi, b)
    found, off = cycles(succ)
    assert len(found) == 1 and not off.any()
    assert sorted(found[0].tolist()) == list(range(x.shape[0]))


def test_line_based_reconnection_annihilates_a_dipole_when_its_lines_meet():
    """examples/dipole_annihilation.toml on the line-based scheme with ``reconnect = true``:
    the two screws of opposite sign (d0 = 5 a) meet in the step that holds the analytic
    t* = pi d0^2 / (2 M mu b^2) = 39.3 of two infinite lines (their finite length speeds the
    approach by 2.4 %, the core slows its end by ~1.5 %, well inside the step of 2), leave two
    small loops round the pinned ends (two cycles) and nothing where they cancelled (no
    monopole within |x| < L/4), with the content and the closedness at round-off and no
    content removed."""
    case = load_case("examples/dipole_annihilation.toml").data
    case = {**case, "transport": {"scheme": "line-based", "reconnect": True},
            "output": {"vtk": False, "plot": False}}
    model, st = dd.init(load_case(case))
    L, d0, dt = 60.0, 5.0, 2.0
    t_star = math.pi * d0**2 / 2.0
    t_meet = None
    while st.t < 44.0 - 1e-9:
        st = dd.step(model, st, dt)
        d = dd.diagnostics(model, st)
        assert d["burgers_content_drift"] <= (st.step + 1) * content_roundoff(st.b, st.xi)
        assert d["closedness_residual_relative"] < 1e-12
        assert d["removed_content"] == 0.0
        if t_meet is None and d["annihilations"] > 0:
            t_meet = st.t
    assert t_meet is not None and t_meet - dt < t_star <= t_meet
    assert not np.any(np.abs(st.x[:, 0]) < L / 4)
    found, off = cycles(line_order(st.x, st.xi, st.b, st.line, st.pinned))
    assert len(found) == 2 and not off.any()


@pytest.mark.slow
def test_frank_read_source_pinches_off_a_loop_and_re_forms():
    """L = 20 a at 1.4 tau_HL with inert arms (the DD codes' pinned segment), reconnection on,
    dt = min(60, 0.2 a / v_max): the source bows out, wraps round its pins, its two arms meet
    behind it and annihilate, and it pinches off a closed loop and re-forms between its pins
    (measured on an AMD Zen 5: the loop detaches at t ~ 2300, step ~ 440, in ~ 40 s; the same
    source with elastic arms stalls behind its pins, docs/dislocations.md).  Asserted: an
    emitted loop (a cycle with no pin) that encloses the re-formed source (a cycle with both
    pins that lies within a few L of the segment), the content and the weak closedness at
    round-off at every step (the content within the gamma_n bound per step), no content lost
    with the debris."""
    L = 20.0
    tau = 1.4 * _tau_hl(L)
    case = _source(L, tau, loop={"arms": "inert"},
                   transport={"reconnect": True, "h_factor": 3.0, "max_turn": 15.0})
    model, st = dd.init(load_case(case))
    vmax, emitted = tau, None
    for _ in range(700):
        st = dd.step(model, st, min(60.0, 0.2 / vmax))
        free = ~st.pinned
        vmax = float(np.max(np.linalg.norm(st.velocity[free], axis=1)))
        d = dd.diagnostics(model, st)
        assert d["burgers_content_drift"] <= (st.step + 1) * content_roundoff(st.b, st.xi)
        assert d["closedness_residual"] < 1e-12
        assert d["removed_content"] == 0.0  # the debris' content went to the nearest line
        if d["annihilations"]:
            found, _ = cycles(line_order(st.x, st.xi, st.b, st.line, st.pinned))
            loops = [c for c in found if not st.pinned[c].any()]
            source = [c for c in found if st.pinned[c].any()]
            if loops and source:
                emitted = (loops, source)
                break
    assert emitted is not None, "no loop was emitted"
    loops, source = emitted
    loop, src = max(loops, key=len), source[0]
    # each line closed on itself (before core.lines.remesh.close_lines the loop and the
    # source were open by +-0.07 a at the pinch-off: its bridges are chords between the
    # positions, which the pushed-forward line elements are not quite)
    for c in loops + source:
        assert np.linalg.norm(st.xi[c].sum(axis=0)) <= (st.step + 1) * content_roundoff(
            st.b, st.xi)
    # the loop encloses the source: its slipped area is large, and it winds once round the
    # segment's middle and round each pin
    area = 0.5 * np.cross(st.x[loop], st.xi[loop]).sum(axis=0)[2]
    assert abs(area) > math.pi * (2 * L) ** 2
    for centre in ([0.0, 0.0], [0.0, -0.5 * L], [0.0, 0.5 * L]):
        q = st.x[loop, :2] - centre
        turn = np.diff(np.unwrap(np.append(np.arctan2(q[:, 1], q[:, 0]),
                                           math.atan2(q[0, 1], q[0, 0]))))
        assert abs(abs(turn.sum()) / (2 * math.pi) - 1.0) < 1e-9
    # the re-formed source: free monopoles between its pins, close to the segment
    free_src = src[~st.pinned[src]]
    assert free_src.size > 10 and np.abs(st.x[free_src, 1]).max() <= 0.5 * L + 1.0
    assert np.abs(st.x[free_src, 0]).max() < L


@pytest.mark.long
def test_the_emission_example_emits_its_first_loop_into_the_sink(tmp_path):
    """examples/frank_read_emission.toml to t = 4000 (fixed dt = 4, about a minute on an AMD
    Zen 5): the first loop pinches off at t ~ 2530 and the sink absorbs it at t ~ 3650;
    annihilations recorded, the content at round-off, no content removed."""
    s = run(load_case("examples/frank_read_emission.toml", ["time.end=4000"]), out=tmp_path)
    f = s["final"]
    assert s["status"] == "completed"
    # the loop pinched off and left through the sink with the work it had done (its slipped
    # area beyond the sink's circle, W = tau b A)
    assert f["annihilations"] > 0 and f["absorbed"] >= 1
    assert f["absorbed_work"] > 0.0553 * math.pi * 80.0**2
    assert f["removed_content"] == 0.0
    # gamma_n |b| L per step (content_roundoff from the summary's counts; |b| = 1 here)
    bound = (1 + s["steps"]) * vd.gamma_n(f["monopoles"]) * f["line_length"]
    assert f["burgers_content_drift"] <= bound
    assert f["closedness_residual"] < 1e-12


@pytest.fixture(scope="module")
def emission_run():
    """examples/frank_read_emission.toml as shipped (to t = 13 200), stepped in Python: the
    pinch-off times, the emitted loops' velocity against the glide-loop reference, and the
    invariants checked every step (docs/dislocations.md "Repeated emission").  An emission
    is the step where the source's sagitta drops from beyond 2 L to below L."""
    case = load_case("examples/frank_read_emission.toml")
    spec = case.loops[0]
    L = spec.length
    pins = np.array(spec.center) + np.outer([-0.5, 0.5], np.array(spec.direction) * L)
    model, st = dd.init(case)
    m = case.material
    tau = -case.stress[3]  # sigma_23 = -tau: +tau b outwards on the emitted loop

    def emitted(st):  # the slipped area and length of the largest pinless cycle
        found, _ = cycles(line_order(st.x, st.xi, st.b, st.line, st.pinned))
        loops = [c for c in found if not st.pinned[c].any()]
        if not loops:
            return None
        c = max(loops, key=len)
        area = 0.5 * abs(np.cross(st.x[c], st.xi[c]).sum(axis=0)[2])
        # the emitted loop closed on itself (core.lines.remesh.close_lines)
        gaps.append((st.t, float(np.linalg.norm(st.xi[c].sum(axis=0))),
                     (st.step + 1) * content_roundoff(st.b, st.xi)))
        return area, float(np.linalg.norm(st.xi[c], axis=1).sum())

    # the emitted loop's mean normal velocity dA/dt / length over 40 time units, 600 and 900
    # after each pinch-off (R ~ 90-110 a), against a circular glide loop of its area
    watch = vd.EmissionWatch(L, lambda R: vd.glide_loop_speed(R, m, spec.burgers,
                                                                spec.normal, tau))
    widest, gaps = [0.0], []

    def widen(st, d):  # reported: pieces out of order count too
        widest[0] = max(widest[0], d["open_content"])

    st, d, broken = vd.follow_emission(
        model, st, case.time.end, case.time.dt, watch,
        lambda st: vd.source_sagitta(st.x, st.xi, st.b, st.line, st.pinned, pins), emitted,
        widen)
    emissions, ratios = watch.emissions, watch.ratios
    print(f"emissions at t = {emissions}, drift {d['burgers_content_drift']:.2e}, largest "
          f"open content {widest[0]:.2e}, emitted loops open by {[g for _, g, _ in gaps]}; "
          f"emitted loop velocity "
          f"/ glide-loop reference "
          f"(R, ratio): {ratios}")
    return dict(emissions=emissions, ratios=ratios, broken=broken, absorbed=st.totals.absorbed,
                gaps=gaps)


@pytest.mark.long
def test_the_emission_example_emits_loops_at_a_steady_period(emission_run):
    """The source emits at least three loops, and the time between emissions is steady to
    10 % (issue 18; measured on the AMD Zen 5: pinch-offs at t = 2532, 5888, 9332, 12900,
    periods 3356, 3444, 3568).  The sink 4 L from the source absorbs each emitted loop
    before the next one pinches off, so every emission after the first starts from the same
    state: the re-formed source with one emitted loop round it.  Every step: the content
    within the gamma_n bound per step, the weak closedness at round-off, no content lost."""
    emissions = emission_run["emissions"]
    assert not emission_run["broken"], emission_run["broken"][:3]
    assert len(emissions) >= 3, emissions
    period = np.diff(emissions)
    assert np.ptp(period[1:] if period.size > 2 else period) <= 0.1 * period.max(), emissions
    assert emission_run["absorbed"] >= len(emissions) - 1


@pytest.mark.long
def test_the_emitted_loops_expand_as_glide_loops(emission_run):
    """The emitted loops expand as the glide-loop test predicts (1 % for an isolated circle),
    to within 2 %: the loop is not a circle (its side next to the source is flattened) and
    feels the source's field (session 13: 0.969 at R = 67 a, 0.994-1.002 at R = 88-107 a).
    Measured (session 18, AMD Zen 5, the lines closed on themselves): 1.002, 1.002, 1.000,
    1.000, 1.002, 1.002 at R = 92-108 a (session 17: 1.001, 1.003, 0.980, 0.993, 1.001,
    0.999; before a removed bridge went to the line it closes, the second loop left its
    pinch-off open by its bridge, 1-1.7 a, and gave 0.979 and 0.957)."""
    ratios, emissions = emission_run["ratios"], emission_run["emissions"]
    assert len(ratios) >= 2 * (len(emissions) - 1)
    assert all(abs(r - 1.0) < 0.02 for _, r in ratios), ratios
    # and each emitted loop is a closed line at every probe, to the content's round-off
    # (measured: at most 2.4e-12; 0.1-1.1 a before session 18)
    assert all(gap <= bound for _, gap, bound in emission_run["gaps"]), emission_run["gaps"]


def test_line_order_links_a_source_to_its_pins_across_a_drifted_first_monopole():
    """The first free monopole next to a point pin turns about it and drifts off: in the
    example at dt = 3 (t = 1 272) it was 0.34 a long and 0.85 a from a pin 0.06 a long, out of
    reach of both their searches (2.5 lengths), and no line was recovered at all.  The pins'
    pass searches as far as 2.5 free spacings: a bowed source (a semicircle of 0.6 a
    monopoles) whose first and last monopoles are so placed is one cycle with its pins and
    arms (without the wider search: no cycle, 158 monopoles loose)."""
    L, R = 20.0, 10.0
    model, st = dd.init(load_case(_source(L, 0.0, loop={"arms": "inert"})))
    pin = st.pinned

    def arc(s):  # arc length s from the pin at -y, through +x, to the pin at +y
        return np.stack([R * np.sin(s / R), -R * np.cos(s / R), 0.0 * s], axis=-1)

    ends = np.concatenate([[0.85 - 0.1675], np.arange(0.85 + 0.1675, math.pi * R - 1.6, 0.6),
                           [math.pi * R - 0.85 - 0.1675, math.pi * R - 0.85 + 0.1675]])
    x = np.vstack([st.x[pin], arc(0.5 * (ends[1:] + ends[:-1]))])
    xi = np.vstack([st.xi[pin], arc(ends[1:]) - arc(ends[:-1])])
    n = ends.size - 1
    b = np.vstack([st.b[pin], np.repeat(st.b[~pin][:1], n, axis=0)])
    pinned = np.concatenate([np.ones(int(pin.sum()), bool), np.zeros(n, bool)])
    line = np.full(x.shape[0], st.line[0])
    assert np.linalg.norm(xi[-1]) == pytest.approx(0.335, rel=1e-3) and np.linalg.norm(x[-1] - x[
        np.flatnonzero(pinned & (np.linalg.norm(xi, axis=1) < 0.2))], axis=1).min() > 0.84
    found, loose = cycles(line_order(x, xi, b, line, pinned))
    assert [c.size for c in found] == [x.shape[0]] and not loose.any()


def test_a_non_screw_monopole_keeps_its_plane_against_a_round_off_tilt():
    """glide.PLANE_HOLD: b x xi of a monopole 6 degrees from screw, its xi tilted out of the
    glide plane z = 0 by 1e-12, amplifies the tilt tenfold; the monopole keeps its plane
    exactly.  A real tilt (1e-3) is followed: the normal is b x xi."""
    from monge.solvers.dislocations.glide import PLANE_HOLD, glide_normals

    model, _ = dd.init(load_case(_source(20.0, 0.0)))
    ang = math.radians(6.0)
    b = np.array([[0.0, 1.0, 0.0]] * 2)
    x = np.array([[5.0, 0, 0], [6.0, 0, 0]])
    normals = np.array([[0.0, 0, 1.0]] * 2)
    xi = np.array([[math.sin(ang), math.cos(ang), 1e-12], [math.sin(ang), math.cos(ang), 1e-3]])
    out, switched = glide_normals(model, x, b, xi, normals)
    assert switched == 0
    assert np.array_equal(out[0], normals[0])
    tilt = math.acos(min(1.0, abs(out[1] @ normals[1])))
    assert tilt > 100 * PLANE_HOLD
    c = np.cross(b[1], xi[1])
    assert np.allclose(out[1], c / np.linalg.norm(c), rtol=0, atol=1e-15)


def test_a_monopole_beyond_every_node_is_named_by_the_stencil():
    """core.lines.NodelessMonopole carries the index of a monopole with no node of its line
    within its support (the retransport makes it a node of its own and builds again)."""
    from monge.core.lines import NodelessMonopole, line_stencil, straight_chain

    x, b, xi = straight_chain([0, 0, 0], [1.0, 0, 0], 10.0, [1.0, 0, 0], 20)
    x = np.vstack([x, [[0.0, 40.0, 0.0]]])
    xi = np.vstack([xi, xi[:1]])
    b = np.vstack([b, b[:1]])
    nodes = np.arange(0, 20, 2)
    with pytest.raises(NodelessMonopole) as err:
        line_stencil(x, b, xi, nodes=nodes, shape="gaussian", closure=False)
    assert err.value.index == 20
    st = line_stencil(x, b, xi, nodes=np.append(nodes, 20), shape="gaussian", closure=False)
    assert st.N.shape[0] == 21
