"""The verdicts of :class:`monge.verification.dislocations.SourceActivation`, the criterion of
a pinned source's dynamic activation (docs/dislocations.md "Activation stress against the
line-based scheme"), on apex histories whose verdict follows from its definition."""

from __future__ import annotations

import math

import numpy as np

from monge.verification.dislocations import SourceActivation, source_apex

L = 40.0
PINS = ((0.0, -0.5 * L, 0.0), (0.0, 0.5 * L, 0.0))
PINNED = np.array([True, False, False, True])


def _state(h, v):
    """Pins at the ends, the apex at sagitta h gliding at v, a second free monopole behind."""
    x = np.array([PINS[0], [h, 0.0, 0.0], [0.5 * h, 10.0, 0.0], PINS[1]])
    vel = np.zeros((4, 3))
    vel[1, 0] = v
    vel[2, 0] = 0.5 * v
    return x, vel


def test_the_apex_is_the_free_monopole_farthest_from_the_pin_segment():
    x, v = _state(7.0, 0.3)
    x[2] = [-9.0, 30.0, 0.0]  # beyond a pin: 10 a from the pin itself, sqrt(81 + 100)
    h, speed = source_apex(x, v, PINNED, PINS)
    assert math.isclose(h, math.hypot(9.0, 10.0)) and speed == 0.15


def test_an_apex_decaying_smoothly_below_the_rest_speed_short_of_the_semicircle_is_at_rest():
    w = SourceActivation(PINS, free_speed=1.0, rest_fraction=1e-3)
    lam, dt, h = 0.01, 30.0, 14.0  # v = v0 exp(-lam t): h approaches h + v / lam
    verdicts = []
    for n in range(40):
        v = 2e-2 * math.exp(-lam * dt * n)
        h += v * dt
        verdicts.append(w.observe(*_state(h, v), PINNED, dt))
        if verdicts[-1]:
            break
    assert verdicts[-1] == "at rest"
    assert w.v < 1e-3 and w.h_end < 0.5 * L
    # not before the speed fell below the rest fraction for SMOOTH_STEPS falling steps
    assert all(v is None for v in verdicts[:-1])


def test_an_apex_that_stops_abruptly_is_not_at_rest():
    w = SourceActivation(PINS, free_speed=1.0)
    out = [w.observe(*_state(14.0, v), PINNED, 30.0) for v in (1e-2, 1e-2, 1e-2, 1e-2, 1e-4,
                                                                 9e-5, 8e-5, 7e-5)]
    assert out == [None] * 8  # a fall by 100x in one step is not a line relaxing


def test_an_apex_faster_than_a_free_dislocation_by_half_is_a_runaway():
    w = SourceActivation(PINS, free_speed=1.0)
    assert w.observe(*_state(10.0, 0.9), PINNED, 1.0) is None
    assert w.observe(*_state(12.0, 1.6), PINNED, 1.0) == "runaway"


def test_past_the_sagitta_of_activation_and_slowing_down_is_not_yet_activated():
    w = SourceActivation(PINS, free_speed=1.0)
    assert w.observe(*_state(25.0, 0.5), PINNED, 1.0) is None  # first step: no speed before
    assert w.observe(*_state(25.4, 0.4), PINNED, 1.0) is None  # slowing
    assert w.observe(*_state(25.9, 0.5), PINNED, 1.0) == "activated"
