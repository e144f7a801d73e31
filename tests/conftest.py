"""Shared test configuration.

Layout: ``tests/unit/<package>/`` tests one package of ``src/monge`` at a time, fast;
``tests/verification/`` runs whole cases against exact or published references. Runs longer than
about 20 s on two cores are marked ``slow``: ``pytest -m "not slow" -n 2`` is the development
command, ``pytest -n 2`` (as CI runs it) runs everything; runs of minutes are marked ``long``
and run only by hand (``pytest -m long``).

Scheduling on xdist workers (see :func:`pytest_collection_modifyitems`): the heavy tests run
first, balanced between the workers, so that no worker is left with a run of minutes at the end
while the other idles.
"""

import os
from collections import defaultdict
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"


@pytest.fixture(scope="session")
def examples_dir() -> Path:
    """The repository's ``examples/`` folder."""
    return EXAMPLES


# --- scheduling the heavy tests first on xdist workers --------------------------------------
#
# pyproject's addopts choose ``--dist worksteal``: each of the n workers is handed one contiguous
# block of the collection (the first N//n items, then the next, ...), and a worker that runs dry
# takes the back half of the busiest worker's queue. Stealing balances short tests well, but a
# test of a minute or two at the end of a block keeps its worker busy while the other idles
# (with ``--dist load``, the former default, the two Taylor rods, items 1498 and 1499 of 1504,
# were among the last handed out, possibly both to one worker). So the heavy tests are moved to
# the fronts of the blocks, heaviest first, spread over the blocks by longest-processing-time
# (each to the block with the least work so far). A heavy test moves with the tests that share
# a module-scoped fixture with it (the beam run, the perforation, the Sod runs of
# test_sod_order): split, the fixture would be set up twice.
#
# Seconds of CPU of the heavy tests (one numba thread, warm cache, measured by hand), for
# the order only: a slow-marked test not listed counts SLOW_S, any other test OTHER_S. Keys are
# node ids, with or without the parameters; a renamed test only loses its place in the order.
HEAVY_S = {
    "tests/verification/test_taylor_anvil.py::test_the_final_shape_meets_the_issue_targets": 105,
    "tests/verification/test_hypervelocity.py::test_3d_fragmenting_impact_closes_its_energy_books"
    "_with_volumetric_averaging": 47,
    "tests/verification/test_solids_verification.py::test_nearly_incompressible_beam_does_not"
    "_lock_with_volumetric_averaging": 39,
    "tests/verification/test_sod_order.py::test_sod_order_at_finest_h": 40,
    "tests/verification/test_sod_order.py::test_sod_order_at_fine_h": 12,
    "tests/verification/test_hypervelocity.py::test_the_perforation_conserves_mass_and_momentum"
    "_and_closes_its_energy_books": 22,
    "tests/unit/mass_transport/test_manifold.py::test_the_decay_rate_converges_at_second_order":
        20,
    "tests/unit/cli/test_run_safety.py::test_sigterm_checkpoints_and_a_restart_is_bitwise_the"
    "_uninterrupted_run[glide_loop_expansion]": 11,
    "tests/unit/cli/test_run_safety.py::test_sigterm_checkpoints_and_a_restart_is_bitwise_the"
    "_uninterrupted_run[sod_shock_tube]": 9,
    "tests/unit/flow/test_flow.py::test_perturbed_confined_gas_stays_at_rest_with_the_pinned"
    "_volume[3d]": 8,
}
SLOW_S = 30.0
OTHER_S = 0.3


def _cost(item: pytest.Item) -> float:
    for key in (item.nodeid, item.nodeid.split("[", 1)[0]):
        if key in HEAVY_S:
            return float(HEAVY_S[key])
    return SLOW_S if item.get_closest_marker("slow") is not None else OTHER_S


def _block_sizes(n_items: int, n_workers: int) -> list[int]:
    """The sizes of the blocks that worksteal hands the idle workers at the start
    (xdist.scheduler.worksteal.check_schedule: each gets len(pending) // workers_remaining)."""
    sizes, left = [], n_items
    for k in range(n_workers, 0, -1):
        sizes.append(left // k)
        left -= sizes[-1]
    return sizes


def _shared_fixtures(item: pytest.Item) -> set[tuple[str, str]]:
    """The module-, class- and package-scoped fixtures ``item`` requests (autouse ones aside:
    every test of their module has them, and they are cheap), each keyed by the node that
    holds its instance; an item of unknown fixtures shares its whole module."""
    module = item.nodeid.split("::", 1)[0]
    info = getattr(item, "_fixtureinfo", None)
    if info is None:
        return {(module, "*")}
    try:
        auto = set(item.session._fixturemanager._getautousenames(item))
    except AttributeError:  # another pytest: treat every fixture as shared
        auto = set()
    keys = set()
    for name, defs in info.name2fixturedefs.items():
        scope = defs[-1].scope if defs else "function"
        if name in auto or scope in ("function", "session"):
            continue
        holder = item.nodeid.rsplit("::", 1)[0] if scope == "class" else (
            module if scope == "module" else defs[-1].baseid)
        keys.add((holder, name))
    return keys


def _groups(items: list[pytest.Item]) -> list[list[pytest.Item]]:
    """``items`` split into groups that share a non-function fixture (connected components),
    each in collection order, the groups in the order of their first items."""
    parent = list(range(len(items)))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    first: dict[tuple[str, str], int] = {}
    for i, it in enumerate(items):
        for key in _shared_fixtures(it):
            j = first.setdefault(key, i)
            parent[find(i)] = find(j)
    groups: dict[int, list[pytest.Item]] = defaultdict(list)
    for i, it in enumerate(items):
        groups[find(i)].append(it)
    return list(groups.values())


def _folder(item: pytest.Item) -> str:
    return item.nodeid.rsplit("/", 1)[0]


def heavy_first(items: list[pytest.Item], n_workers: int) -> list[pytest.Item]:
    """``items`` reordered for ``n_workers`` worksteal workers: the heavy tests (slow-marked or
    in HEAVY_S), each with the tests that share a module-scoped fixture with it, at the fronts
    of the workers' blocks, heaviest first and balanced over the blocks; the other items keep
    their order and fill the blocks."""
    if n_workers < 2:
        return items
    heavy = [(sum(map(_cost, g)), g) for g in _groups(items) if any(_cost(it) > OTHER_S
                                                                   for it in g)]
    if not heavy:
        return items
    lanes: list[list[list[pytest.Item]]] = [[] for _ in range(n_workers)]
    work = [0.0] * n_workers
    for cost, group in sorted(heavy, key=lambda cg: -cg[0]):  # LPT; sorted() is stable
        k = min(range(n_workers), key=lambda k: (work[k], k))
        lanes[k].append(group)
        work[k] += cost
    # On a cold numba cache the first tests of a worker compile their kernels: a lane after the
    # first starts with its heaviest group from a folder that no earlier lane starts in, so that
    # two workers do not compile the same kernels at once (the two Taylor rods, one per lane,
    # would both compile the flow kernels: 47 s of CPU for one step of a 2D gas box, cold).
    firsts: set[str] = set()
    for lane in lanes:
        if lane:
            k = next((k for k, g in enumerate(lane) if _folder(g[0]) not in firsts), 0)
            lane.insert(0, lane.pop(k))
            firsts.add(_folder(lane[0][0]))
    moved = {id(it) for _, g in heavy for it in g}
    rest = [it for it in items if id(it) not in moved]
    order: list[pytest.Item] = []
    for lane, size in zip(lanes, _block_sizes(len(items), n_workers), strict=True):
        block = [it for g in lane for it in g]
        take = max(0, size - len(block))  # a lane larger than its block spills into the next
        order += block + rest[:take]
        rest = rest[take:]
    return order + rest


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


@pytest.hookimpl(tryfirst=True)  # before xdist's own, which turns "no" into "load"
def pytest_cmdline_main(config: pytest.Config) -> None:
    """With ``-n N`` and no ``--dist``, schedule by work stealing (the heavy tests first, below).
    Set here rather than as ``--dist worksteal`` in pytest's addopts, which broke
    ``pytest -p no:xdist`` ("unrecognized arguments")."""
    if getattr(config.option, "numprocesses", None) and getattr(config.option, "dist",
                                                                  None) == "no":
        config.option.dist = "worksteal"


def pytest_configure(config: pytest.Config) -> None:
    """On an xdist worker, numba threads of the worker's share of the cores (one on the CI
    machine: two workers, two cores). Two threads per worker on two cores start every parallel
    kernel on a core that the other worker holds, and wait for it: on a shared 2-core machine
    the decay of a spherical harmonic (tests/unit/mass_transport/test_manifold.py, h = 0.07)
    took 15.8 s of CPU on two threads against 5.6 s on one (the same errors), the two confined
    gas boxes of tests/unit/flow/test_flow.py over 68 s (unfinished) against 12 s. In CI the
    tests that step a solver themselves ran 3–7 times their one-thread time (the confined gas
    in 3D 51 s, 7.5 s of CPU on one thread). The driver already runs small clouds on one thread
    (monge.core.threads); this does the same for the tests. The ceiling
    numba.config.NUMBA_NUM_THREADS is left as it is, so that a test of thread independence
    (tests/unit/dislocations/test_pair_kernels.py) still runs on 2."""
    workerinput = getattr(config, "workerinput", None)
    if workerinput is None:
        return
    import numba

    share = max(1, _cores() // int(workerinput["workercount"]))
    numba.set_num_threads(min(share, numba.config.NUMBA_NUM_THREADS))


@pytest.hookimpl(optionalhook=True)  # an xdist hook, run by the controller for each worker
def pytest_configure_node(node) -> None:
    # A worker's own option.dist is "no": tell it how the controller schedules.
    node.workerinput["monge_dist"] = node.config.getoption("dist")


@pytest.hookimpl(trylast=True)  # after -m/-k deselection: the blocks are of what runs
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    workerinput = getattr(config, "workerinput", None)  # set on xdist workers only
    if workerinput is None or workerinput.get("monge_dist") != "worksteal":
        return  # one process, or another xdist mode: the collection order is as good as any
    # Every worker computes the same order from the same collection, as xdist requires.
    items[:] = heavy_first(items, int(workerinput["workercount"]))
