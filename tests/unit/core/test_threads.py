"""monge.core.threads: small problems run on one numba thread, and the caller's count comes
back after them (every family's step called from Python, as `monge run` does)."""

from __future__ import annotations

from types import SimpleNamespace

import numba
import numpy as np
import pytest

from monge.core.threads import SERIAL_BELOW, small_on_one_thread, threads_for
from monge.registry import FAMILIES, load


@pytest.fixture
def two_threads():
    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("numba has one thread on this machine")
    before = numba.get_num_threads()
    numba.set_num_threads(2)
    yield
    numba.set_num_threads(before)


def test_a_small_problem_runs_on_one_thread_and_the_count_comes_back(two_threads):
    with threads_for(SERIAL_BELOW - 1) as n:
        assert n == 1 and numba.get_num_threads() == 1
    assert numba.get_num_threads() == 2
    with threads_for(SERIAL_BELOW) as n:
        assert n == 2 and numba.get_num_threads() == 2
    with pytest.raises(RuntimeError), threads_for(10):
        raise RuntimeError
    assert numba.get_num_threads() == 2


def test_the_dislocation_step_runs_a_small_source_on_one_thread(two_threads, monkeypatch):
    import importlib

    import monge.solvers.dislocations as dd
    from monge.case import load_case

    step = importlib.import_module("monge.solvers.dislocations.step")
    seen = []
    advance = step._advance

    def spy(model, st, dt):
        seen.append(numba.get_num_threads())
        return advance(model, st, dt)

    monkeypatch.setattr(step, "_advance", spy)
    case = load_case("examples/frank_read_emission.toml", ["time.end=8"])
    model, st = dd.init(case)
    st = dd.step(model, st, 4.0)
    assert seen == [1] and numba.get_num_threads() == 2


@pytest.mark.parametrize("problem", sorted(FAMILIES))
def test_every_family_exports_a_step_that_runs_small_problems_on_one_thread(problem):
    assert getattr(load(FAMILIES[problem].solver).step, "small_on_one_thread", False)


def test_a_wrapped_step_sees_one_thread_for_a_small_state_and_all_for_a_large_one(two_threads):
    @small_on_one_thread
    def step(model, state, dt):
        return numba.get_num_threads()

    def state(n):
        return SimpleNamespace(points=np.zeros((n, 3)))

    assert step(None, state(100), 1.0) == 1 and numba.get_num_threads() == 2
    assert step(None, state(SERIAL_BELOW), 1.0) == 2
