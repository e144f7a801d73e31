"""Repeated emission on the line-free scheme (issue 18, "Frank-Read": at least three loops at
1.4 tau_HL, a steady period, loops that expand as glide loops, the invariants at round-off).

examples/frank_read_emission_line_free.toml as shipped, and with its resolution and filter
keys left to the scheme's defaults (measured: pinch-offs at t = 2 120, 4 692 and 7 264, the
loops at 1.0030-1.0034 of the glide loop's speed), stepped in Python with no line order:
the source's sagitta and the emitted loops are read off the measure's clusters
(:func:`monge.verification.dislocations.cluster_sagitta`), the loops' speed is checked against
the circular glide loop's (:func:`monge.verification.dislocations.glide_loop_speed`), and the
invariants are checked at every step (docs/dislocations.md "Emission on the line-free
scheme")."""

from __future__ import annotations

import numpy as np
import pytest

import monge.solvers.dislocations as dd
from monge.case import load_case
from monge.solvers.dislocations import measure as ms
from monge.verification import dislocations as vd

EXAMPLE = "examples/frank_read_emission_line_free.toml"
# the keys left to their defaults in the "defaults" run: the scheme, the resolution, the map's
# support and the remeshing filters (the step limits max_step and max_turn are kept)
TUNED = ("scheme", "max_spacing", "min_spacing", "target_spacing", "support", "resync",
         "smooth", "closure_metric")


def _case(keys: str):
    """The example as shipped, or with the keys of ``TUNED`` left to their defaults (a coarser
    source, 1 a instead of 0.48 a, with the map's support 2.5 a instead of 6 a)."""
    if keys == "shipped":
        return load_case(EXAMPLE)
    data = load_case(EXAMPLE).data
    transport = {k: v for k, v in data["transport"].items() if k not in TUNED}
    return load_case({**data, "transport": transport})


@pytest.fixture(scope="module", params=["shipped", "defaults"])
def line_free_emission_run(request):
    """The example to its time.end.  An emission is the step where the source's sagitta drops
    from beyond 2 L to below L.  Each emitted loop's mean normal velocity, dA/dt over its
    length across 40 time units at 600 and 900 after its pinch-off (R ~ 90-110 a, inside the
    sink's 80 a until it has wholly crossed it), is divided by the glide loop's speed at the
    radius of its area."""
    case = _case(request.param)
    assert case.transport.scheme == "line-free"
    spec = case.loops[0]
    L = spec.length
    pins = np.array(spec.center) + np.outer([-0.5, 0.5], np.array(spec.direction) * L)
    reach = 1.5 * case.transport.max_spacing
    tau = -case.stress[3]  # sigma_23 = -tau: +tau b outwards on the emitted loop
    model, st = dd.init(case)

    def emitted(st):  # the slipped area and length of the largest pinless cluster
        lab = ms.clusters(st.x, st.b, reach)
        loops = np.setdiff1d(np.unique(lab), lab[st.pinned])
        if loops.size == 0:
            return None
        sizes = [np.count_nonzero(lab == k) for k in loops]
        c = lab == loops[int(np.argmax(sizes))]
        area = 0.5 * abs(np.cross(st.x[c], st.xi[c]).sum(axis=0)[2])
        return area, float(np.linalg.norm(st.xi[c], axis=1).sum())

    watch = vd.EmissionWatch(L, lambda R: vd.glide_loop_speed(R, case.material, spec.burgers,
                                                                spec.normal, tau))
    st, d, broken = vd.follow_emission(
        model, st, case.time.end, case.time.dt, watch,
        lambda st: vd.cluster_sagitta(st.x, st.b, st.pinned, pins, reach), emitted)
    emissions, ratios = watch.emissions, watch.ratios
    print(f"{request.param}: line-free emissions at t = {emissions}, drift "
          f"{d['burgers_content_drift']:.2e}, absorbed {st.totals.absorbed}, annihilations "
          f"{st.totals.annihilations}; emitted "
          f"loop velocity / glide-loop reference (R, ratio): {ratios}")
    return dict(emissions=emissions, ratios=ratios, broken=broken, absorbed=st.totals.absorbed)


@pytest.mark.long  # about 40 min of one core as shipped, 12-20 min with the defaults
def test_the_line_free_source_emits_loops_at_a_steady_period(line_free_emission_run):
    """At least three emissions, the time between them steady to 10 %, the sink absorbing
    each loop before the next pinches off, and at every step the content within the gamma_n
    bound per step, the weak closedness at round-off and no content lost."""
    run = line_free_emission_run
    assert not run["broken"], run["broken"][:3]
    emissions = run["emissions"]
    assert len(emissions) >= 3, emissions
    period = np.diff(emissions)
    assert np.ptp(period) <= 0.1 * period.max(), emissions
    assert run["absorbed"] >= len(emissions) - 1


@pytest.mark.long
def test_the_line_free_emitted_loops_expand_as_glide_loops(line_free_emission_run):
    """The emitted loops expand as the glide loop does, to 2 % (the tolerance of the
    line-based test: the loop is not a circle, its side next to the source is flattened, and
    it feels the source's field)."""
    ratios, emissions = line_free_emission_run["ratios"], line_free_emission_run["emissions"]
    assert len(ratios) >= 2 * (len(emissions) - 1), ratios
    assert all(abs(r - 1.0) < 0.02 for _, r in ratios), ratios
