"""monge.core.threads: small problems run on one numba thread, and the caller's count comes
back after them (the dislocation step called from Python, as `monge run` does)."""

from __future__ import annotations

import numba
import pytest

from monge.core.threads import SERIAL_BELOW, threads_for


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
