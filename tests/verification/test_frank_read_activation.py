"""The dynamic activation stress of a Frank-Read source, line-free against line-based
(issue 18, "Agreement with the line-based scheme": within 2 %).

The source of ``benchmarks/bench_frank_read_activation.py``: L = 40 a, screw (b along the
segment), on z = 0 under tau = factor x tau_HL (the Hirth & Lothe line-tension estimate with
the core line tension), steps dt = min(30, 0.8 a / v_max), decided step by step from its apex
by :class:`monge.verification.dislocations.SourceActivation`, the same rule on both schemes.
The line-based scheme at its default spacing (0.68 a); the line-free one at 0.4 a
(``max_spacing`` 0.48 a), with the support of its map 4.5 a (about ten spacings) and the
positions re-synchronised with the line elements at every remeshing (``resync`` = 1): at the
default spacing the line-free source does not stay in one piece next to its pins for the
hundreds of steps that coming to rest takes (docs/dislocations.md "Activation stress").

Each run brackets the threshold from one side, so four runs bound the relative difference of
the two thresholds: line-based at rest at 1.07 and activated at 1.08, line-free at rest at
1.06 and activated at 1.08 give a difference between 1.06 / 1.08 - 1 = -1.9 % and
1.08 / 1.07 - 1 = +0.9 %, within 2 % whatever the thresholds inside the brackets.  Measured
(AMD EPYC Zen 5, one thread each): 53, 107, 73 and 133 s; line-free also activated at 1.07
(1 100 steps through a bottleneck of 1.4e-3 M tau b, against 1.5e-3 for the line-based
scheme at 1.08), so its threshold lies in [1.06, 1.07] and the line-based one in
[1.07, 1.08].

The keys of examples/frank_read_emission_line_free.toml (the map's support 6 a, ``smooth`` = 1
and ``closure_metric`` = 0.25 as well) give the same bracket (session 21, AMD EPYC Zen 5, one
thread each): at rest at 1.06 (h = 0.353 L, 358 steps, 125 s) and activated at 1.08 (534
steps, 136 s; bottleneck 1.4e-2 M tau b at h = 0.393 L).
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

# the keys the bracket was measured with (session 19): the orientation filter off, as it was
# by default then (its default is now 1, as in EMISSION, which gives the same bracket)
LINE_FREE = {"max_spacing": 0.48, "min_spacing": 0.16, "target_spacing": 0.32,
             "support": 4.5, "resync": 1.0, "smooth": 0.0}
# the transport keys of examples/frank_read_emission_line_free.toml
EMISSION = {**LINE_FREE, "support": 6.0, "smooth": 1.0, "closure_metric": 0.25}
KEYS = {"activation": LINE_FREE, "emission": EMISSION}
RUNS = (("line-based", 1.07, "at rest"), ("line-based", 1.08, "activated"),
        ("line-free", 1.06, "at rest"), ("line-free", 1.08, "activated"))


@functools.cache  # the line-based runs serve both tests
def _run(scheme: str, factor: float, keys: str = "activation",
         max_steps: int = 2000) -> tuple[str, dict]:
    import monge.solvers.dislocations as dd
    from monge.case import load_case
    from monge.verification.dislocations import (
        SOURCE_LENGTH,
        SOURCE_MATERIAL,
        SourceActivation,
        frank_read_source_case,
    )

    if scheme == "line-free":
        case, tau = frank_read_source_case(factor, scheme, 100, KEYS[keys])
    else:
        case, tau = frank_read_source_case(factor, scheme, 53)
    model, st = dd.init(load_case(case))
    free_speed = tau / SOURCE_MATERIAL["drag"]  # M tau b, b = 1
    half = 0.5 * SOURCE_LENGTH
    watch = SourceActivation(((0, -half, 0), (0, half, 0)), free_speed)
    vmax, verdict = tau, None
    for _ in range(max_steps):
        dt = min(30.0, 0.8 / vmax)
        st = dd.step(model, st, dt)
        vmax = float(np.max(np.linalg.norm(st.velocity[~st.pinned], axis=1)))
        verdict = watch.observe(st.x, st.velocity, st.pinned, dt)
        if verdict:
            break
    return verdict or "undecided", {**dd.diagnostics(model, st), "steps": st.step}


def _within_2_percent(keys: str) -> None:
    from monge.verification.dislocations import gamma_n

    verdicts = {}
    for scheme, factor, _ in RUNS:
        # (the line-based runs take no line-free keys: one cached run serves both tests)
        verdict, d = _run(scheme, factor, keys if scheme == "line-free" else "activation")
        verdicts[scheme, factor] = verdict
        # the invariants through the whole run: Burgers content (gamma_n |b| L per step, as in
        # test_frank_read_emission; |b| = 1) and weak closedness
        bound = (1 + d["steps"]) * gamma_n(d["monopoles"]) * d["line_length"]
        assert d["burgers_content_drift"] <= bound, (scheme, factor)
        assert d["closedness_residual"] < 1e-13, (scheme, factor)
        assert d["removed"] == 0, (scheme, factor)
    assert verdicts == {(s, f): e for s, f, e in RUNS}, verdicts
    brackets = {}
    for scheme in ("line-based", "line-free"):
        rest = max(f for (s, f), v in verdicts.items() if s == scheme and v == "at rest")
        active = min(f for (s, f), v in verdicts.items() if s == scheme and v == "activated")
        assert rest < active
        brackets[scheme] = rest, active
    (a_lo, a_hi), (b_lo, b_hi) = brackets["line-free"], brackets["line-based"]
    assert -0.02 <= a_lo / b_hi - 1 and a_hi / b_lo - 1 <= 0.02


@pytest.mark.long  # about 6 min of one core (four runs of 350-900 steps)
def test_line_free_activation_stress_is_within_2_percent_of_the_line_based():
    _within_2_percent("activation")


@pytest.mark.long  # about 4.5 min of one core more where the line-based runs are cached
def test_line_free_activation_stress_at_the_emission_keys_is_within_2_percent():
    """The keys that make the line-free source emit its first loop cleanly (support 6 a,
    smooth = 1, closure_metric = 0.25): the same bracket."""
    _within_2_percent("emission")
