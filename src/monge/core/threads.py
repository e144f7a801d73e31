"""How many numba threads a problem of a given size runs on.

A parallel kernel launch costs tens of µs, and far more when the cores are shared or the
threads have slept (a step of a dislocation solver spends most of its time in scipy's L-BFGS,
between launches): below :data:`SERIAL_BELOW` points, monopoles or particles a problem runs
faster on the calling thread alone. Measured on an AMD EPYC (2 cores): Sod, 400 points, to
t = 0.05, 1.0 s on one thread against 18 s on two of a loaded machine; the Frank-Read source
of 152 monopoles stepped from Python, 17 ms per step on one thread against 41-51 ms on two.

Every family's exported ``step`` is wrapped in :func:`small_on_one_thread` (a test checks it),
so that a small problem stepped from the Python API runs as it does under ``monge run``, whose
driver puts a small run on one thread for the whole loop.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import numba

SERIAL_BELOW = 20000


def serial_for(size: int) -> bool:
    """Whether a problem of ``size`` points (monopoles, particles) runs on one thread."""
    return size < SERIAL_BELOW


@contextmanager
def threads_for(size: int) -> Iterator[int]:
    """Run the block on one numba thread where ``size`` is small (:func:`serial_for`), and
    restore the caller's thread count after it; yields the count the block runs on. The count
    is per calling thread in numba, so this changes nothing for other threads."""
    before = numba.get_num_threads()
    if not serial_for(size) or before == 1:
        yield before
        return
    numba.set_num_threads(1)
    try:
        yield 1
    finally:
        numba.set_num_threads(before)


def small_on_one_thread(step: Callable) -> Callable:
    """A solver's ``step(model, state, dt)`` that runs on one numba thread where the state's
    ``points`` are few (:func:`threads_for`), and on the caller's threads otherwise."""

    @functools.wraps(step)
    def run(model, state, dt):
        with threads_for(state.points.shape[0]):
            return step(model, state, dt)

    run.small_on_one_thread = True
    return run
