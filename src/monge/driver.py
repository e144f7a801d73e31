"""The time loop, written once for every solver: time control, snapshots, progress, failures.

A solver is a module that satisfies :class:`monge.solvers.base.Solver` (after JAX-MD's init/step
pairs; the model holds what stays constant during a run, the state what changes); the registry
(:data:`monge.registry.FAMILIES`) names it, its plot and its verification module. ``summary.json``
has ``mass_initial``/``mass_final`` when ``diagnostics`` reports ``mass``, the errors that
:mod:`monge.verification` measures at every snapshot and at the end, and the solver's optional
``summary_fields``.

Example:
    >>> import tempfile
    >>> case = {"problem": "mass-transport", "dim": 1, "name": "doc",
    ...         "domain": {"shape": "box", "lower": [-1], "upper": [1]},
    ...         "discretization": {"h": 0.1}, "initial": {"density": "1 + exp(-x**2/0.1)"},
    ...         "physics": {"diffusivity": 0.01}, "time": {"end": 0.05},
    ...         "output": {"vtk": False, "plot": False}}
    >>> s = run(case, out=tempfile.mkdtemp())
    >>> abs(s["mass_final"] - s["mass_initial"]) < 1e-12 * s["mass_initial"]
    True
"""

from __future__ import annotations

import json
import math
import platform
import time
from pathlib import Path
from types import ModuleType

import numba
import numpy as np

from monge import rundir, verification
from monge._version import __version__
from monge.case import is_case, load_case, resolved
from monge.core.threads import serial_for
from monge.errors import CaseError, Interrupted, MongeError, NumericalError
from monge.output import Writer, jsonable, read_checkpoint, write_checkpoint, write_json
from monge.progress import Progress
from monge.registry import FAMILIES, load
from monge.results import Result
from monge.signals import StopSignals
from monge.solvers.base import optional_hook


def _solver(problem: str) -> ModuleType:
    return load(FAMILIES[problem].solver)


def _finite(fields: dict[str, np.ndarray]) -> str | None:
    for k, v in fields.items():
        if not np.all(np.isfinite(v)):
            return k
    return None


CHECKPOINT_FORMAT = 1  # attrs["format"] of checkpoint.h5; a restart refuses any other
MAX_STEPS = 10_000_000
# Keys a restart may change: how long to run and what to write.
RESTARTABLE = ("time.end", "output.")
# ... except where time.end is not how long to run but a parameter of the solution: the
# duration T of a free-particles path (docs/free_particles.md), computed whole in init.
FIXED_ON_RESTART = {"free-particles": {"time.end": "the duration T of the path"}}


def run(case, out: str | Path | None = None, overrides=(), quiet: bool = True,
        restart: bool = False, max_steps: int = MAX_STEPS) -> Result:
    """Run a case (path, dict or loaded case) and write its output; returns its
    :class:`~monge.results.Result`: the summary (a dict, as ``summary.json``) with the
    snapshots it wrote (``result.snapshot(i)``, ``result.times``, as :func:`monge.open`).

    ``restart``: continue from ``out/checkpoint.h5`` (the case may change ``time.end`` and
    ``output.*`` only). ``max_steps``: refuse a case that would take more steps.

    Raises :class:`~monge.errors.CaseError` for an invalid case or argument,
    :class:`~monge.errors.NumericalError` when the run fails numerically and
    :class:`~monge.errors.Interrupted` on SIGINT or SIGTERM; in the last two cases the
    snapshots already written are kept and ``summary.json`` records the end.
    """
    if isinstance(case, str | Path | dict) or is_case(case):
        case = load_case(case, overrides)  # a loaded case comes back as it is, or overridden
    else:
        raise TypeError("monge.run: case must be a TOML path, a dict or a case from "
                        f"monge.load_case, got {type(case).__name__}")
    if out is not None and not isinstance(out, str | Path):
        raise TypeError(f"monge.run: out must be a path, got {type(out).__name__}")
    if isinstance(max_steps, bool) or not isinstance(max_steps, int | np.integer):
        raise TypeError(f"monge.run: max_steps must be an integer, got {max_steps!r}")
    threads = numba.get_num_threads()
    out = rundir.prepare(out if out is not None else Path("out") / case.name)
    try:
        with rundir.Lock(out), StopSignals() as signals:
            rundir.clear_temporaries(out)
            return Result(out, _run(case, out, quiet, restart, max_steps, signals), case)
    finally:
        numba.set_num_threads(threads)


def _run(case, out: Path, quiet: bool, restart: bool, max_steps: int, signals) -> dict:
    progress = Progress(case, quiet)
    r = _Run(case, out, restart, progress)
    try:
        r.start(max_steps)
        r.loop(progress, signals, max_steps)
    except Interrupted as exc:
        progress.close()
        r.finish("interrupted", f"{exc}; last checkpoint {r.last_checkpoint}")
        raise Interrupted(exc.signal_name, exc.exit_code,
                          f"{exc}; last checkpoint {r.last_checkpoint}") from None
    except NumericalError as exc:
        progress.close()
        r.finish("failed", str(exc))
        raise
    except KeyboardInterrupt:
        progress.close()
        r.finish("interrupted", "interrupted by the user")
        raise
    except MongeError as exc:
        progress.close()
        r.finish("failed", str(exc))
        raise
    except Exception as exc:
        # a bug, not a contract error: it still propagates (traceback, exit 1), but the
        # folder's summary must not stay "running" as if the run were alive
        progress.close()
        try:
            r.finish("failed", f"{type(exc).__name__}: {exc}")
        except Exception:  # noqa: BLE001 - the state itself may be what is broken
            r.state = None
            r.finish("failed", f"{type(exc).__name__}: {exc}")
        raise
    progress.close()
    r.finish("completed")
    plotting = FAMILIES[case.problem].plotting
    if case.output.plot and plotting is not None:
        load(plotting).plot(r.model, r.state, r.summary, out / f"{case.name}.png")
    return r.summary


def _environment() -> dict:
    return {"python": platform.python_version(), "numpy": np.__version__,
            "numba": numba.__version__, "threads": numba.get_num_threads(),
            "machine": platform.machine()}


def _flat(d, prefix: str = "") -> dict:
    if isinstance(d, dict):
        out = {}
        for k, v in d.items():
            out.update(_flat(v, f"{prefix}{k}."))
        return out
    if isinstance(d, list):
        out = {}
        for i, v in enumerate(d):
            out.update(_flat(v, f"{prefix}{i}."))
        return out
    return {prefix[:-1]: d}


def _attr(attrs: dict, key: str):
    v = attrs.get(key)
    return v.decode() if isinstance(v, bytes) else v


def read_restart(path: Path, case) -> tuple[dict, dict]:
    """The arrays and attributes of the checkpoint ``path`` for a restart of ``case``: a
    CaseError naming ``--restart`` when it cannot be read, has another format, or was written
    for a case that differs in more than ``time.end`` and ``output.*`` (serial and MPI runs,
    :mod:`monge.parallel.run`, check their checkpoints alike)."""
    try:
        arrays, attrs = read_checkpoint(path)
    except OSError as exc:
        raise CaseError("--restart", f"cannot read {path}: {exc}") from None
    fmt = attrs.get("format")
    if fmt is None or int(fmt) != CHECKPOINT_FORMAT:
        raise CaseError("--restart", f"{path} has checkpoint format {fmt}, this version "
                        f"reads {CHECKPOINT_FORMAT}")
    then = _flat(json.loads(_attr(attrs, "case")))
    now = _flat(json.loads(json.dumps(case.data, default=str)))
    fixed = FIXED_ON_RESTART.get(case.problem, {})
    changed = sorted(k for k in set(then) | set(now) if then.get(k) != now.get(k)
                     and (k in fixed or not k.startswith(RESTARTABLE)))
    if changed:
        may = "output.*" if "time.end" in fixed else "time.end and output.*"
        why = "".join(f"; {k} of a {case.problem} case is {fixed[k]}" for k in changed
                      if k in fixed)
        raise CaseError("--restart", "the case differs from the checkpoint's in "
                        f"{', '.join(changed)} (only {may} may change{why})")
    try:
        t = float(json.loads(_attr(attrs, "history"))[-1]["time"])
    except (TypeError, ValueError, KeyError, IndexError):
        t = None  # no history to read the time from: the solver's restore checks the rest
    if t is not None and case.time.end < t * (1 - 1e-12):
        # the loop would take no step and the summary report t > time.end
        raise CaseError("time.end", f"{case.time.end:g} is before the checkpoint's time "
                        f"{t:g}: a restart continues a run forward")
    return arrays, attrs


class _Run:
    """One run of one case: the solver's model and current state, the snapshots written so far
    and the summary being built. :meth:`start` discretises (or restores a checkpoint), the time
    loop is :meth:`loop`; :meth:`finish` writes ``summary.json`` whatever the outcome."""

    def __init__(self, case, out: Path, restart: bool, progress):
        self.case, self.out, self.restart, self.progress = case, out, restart, progress
        self.sim = _solver(case.problem)
        self.wall0 = time.perf_counter()
        self.model = self.state = None
        self.writer = None
        self.history: list[dict] = []
        self.last_checkpoint = "none"
        self.summary = {"name": case.name, "problem": case.problem, "version": __version__,
                        "case": case.data, "resolved": resolved(case),
                        # the folder the case's relative file paths ([[bodies]] mesh) start from
                        "case_dir": getattr(case, "base", None),
                        "environment": _environment(), "status": "running"}
        if restart:
            self.checkpoint = self._read_checkpoint()
        # From here on the folder's summary is this run's: an earlier run's must not stand.
        write_json(out / "summary.json", {**self.summary, "steps": 0})

    def _read_checkpoint(self) -> tuple[dict, dict]:
        path = self.out / "checkpoint.h5"
        if not path.is_file():
            raise CaseError("--restart", f"no checkpoint.h5 in {self.out}")
        if optional_hook(self.sim, "restore") is None:
            raise CaseError("--restart", f"problem {self.case.problem!r} cannot restart")
        return read_restart(path, self.case)

    def start(self, max_steps: int = MAX_STEPS) -> None:
        """The state at t = 0, or at the checkpoint of a restart; the first snapshot. A fixed
        Δt that needs more than ``max_steps`` steps is refused before any work."""
        case = self.case
        if case.time.dt is not None:
            self._check_steps(case.time.dt, max_steps, t=0.0)
        # The loop never reuses a state, so a step may free the old one's arrays.
        self.model, self.state = self.sim.init(case, consume_states=True)
        resume = None
        if self.restart:
            arrays, attrs = self.checkpoint
            self.state = self.sim.restore(self.model, arrays, attrs)
            self.history = json.loads(_attr(attrs, "history"))
            resume = tuple(json.loads(_attr(attrs, k)) for k in ("points_series",
                                                                  "nodes_series"))
            self.summary["restarted_from"] = {"step": self.state.step, "time": self.state.t}
        if serial_for(self.state.points.shape[0]):  # small runs: one thread (core.threads)
            numba.set_num_threads(1)
        self.summary["environment"]["threads"] = numba.get_num_threads()
        self.writer = Writer(self.out, case.name, case.output.vtk, resume=resume)
        if not self.restart:
            self.snapshot()

    def next_dt(self) -> float:
        """The case's Δt or the solver's stable one, cut so that the run ends on ``end``."""
        case, state = self.case, self.state
        end = case.time.end
        dt = case.time.dt if case.time.dt is not None else self.sim.stable_dt(self.model, state)
        if not (dt > 0 and math.isfinite(dt)):
            dt = end - state.t
        remaining = end - state.t
        if remaining < 1.01 * dt:
            dt = remaining
        return dt

    def loop(self, progress, signals, max_steps: int = MAX_STEPS) -> None:
        """Step to ``[time] end``, a snapshot every ``[output] every`` steps and at the end; a
        signal stops it at a step boundary, after a snapshot of the state there."""
        end, every = self.case.time.end, self.case.output.every
        last_snap = self.state.step
        progress.start(self.state.t)
        first = True
        while self.state.t < end * (1 - 1e-12) and end - self.state.t > 1e-15:
            signals.check(self.state)
            dt = self.next_dt()
            if first:
                self._check_steps(dt, max_steps)
                first = False
            if self.state.step >= max_steps:
                raise NumericalError(f"{self.state.step} steps without reaching time.end "
                                     f"(--max-steps {max_steps}); t = {self.state.t:.6g}, "
                                     f"dt = {dt:.3g}")
            t_before = self.state.t
            self.state = self.sim.step(self.model, self.state, dt)
            progress(self.state, dt, self.state.t - t_before)
            if self.state.step % every == 0 or signals.received is not None:
                self.snapshot()
                last_snap = self.state.step
        if last_snap != self.state.step:
            self.snapshot()

    def _check_steps(self, dt: float, max_steps: int, t: float | None = None) -> None:
        """Refuse a run whose first step says it would take more than ``max_steps`` steps."""
        n = (self.case.time.end - (self.state.t if t is None else t)) / dt
        if n > max_steps:
            key = "time.dt" if self.case.time.dt is not None else "time.end"
            raise CaseError(key, f"about {n:.3g} steps of {dt:.3g} to reach time.end = "
                            f"{self.case.time.end:g}, more than --max-steps {max_steps}")

    def snapshot(self) -> None:
        """Write the point and node fields, record the diagnostics and errors, checkpoint."""
        sim, model, state, case = self.sim, self.model, self.state, self.case
        pf = sim.point_fields(model, state)
        bad = _finite(pf)
        if bad:
            raise NumericalError(f"non-finite '{bad}' at step {state.step}, t = {state.t:.6g}")
        # Optional: the points' cells and their data (a membrane's triangles; vertex cells
        # when the solver has no such hook), and surfaces written besides the points (the
        # membranes around a fluid).
        point_cells = optional_hook(sim, "point_cells")
        surfaces = optional_hook(sim, "surfaces")
        cells, cell_data = (point_cells(model, state) if point_cells is not None
                            and self.writer.vtk else (None, None))
        self.writer.snapshot(state.t, state.points, pf, state.nodes,
                             sim.node_fields(model, state), cells, cell_data,
                             surfaces(model, state) if surfaces is not None
                             and self.writer.vtk else None)
        self.history.append({"step": state.step, "time": state.t,
                             **sim.diagnostics(model, state),
                             **verification.errors(case, model, state)})
        checkpoint_arrays = optional_hook(sim, "checkpoint_arrays")
        if checkpoint_arrays is not None:
            arrays, attrs = checkpoint_arrays(model, state)
            dumps = lambda v: json.dumps(v, default=jsonable)  # noqa: E731
            write_checkpoint(self.out / "checkpoint.h5", arrays, {
                **attrs, "version": __version__, "case": case.data,
                "format": CHECKPOINT_FORMAT, "history": dumps(self.history),
                "points_series": dumps(self.writer.points_series),
                "nodes_series": dumps(self.writer.nodes_series)})
            self.last_checkpoint = (f"{self.out / 'checkpoint.h5'} (step {state.step}, "
                                    f"t = {state.t:.6g})")

    def finish(self, status: str, error: str | None = None) -> None:
        """Fill in the summary (totals, final diagnostics, errors, the solver's and the
        verification's fields) and write ``summary.json``."""
        summary = self.summary
        summary.update({"status": status, "wall_time_s": time.perf_counter() - self.wall0})
        if error:
            summary["error"] = error
        if self.state is None:  # failed before the first state existed
            summary.update({"steps": 0, "history": [], "snapshots": []})
            write_json(self.out / "summary.json", summary)
            return
        sim, model, state, case, history = (self.sim, self.model, self.state, self.case,
                                             self.history)
        errors = verification.errors(case, model, state)
        final = {**sim.diagnostics(model, state), **errors}
        totals = {}  # a solver without "mass" (dislocations) gives its totals by summary_fields
        if "mass" in final:
            totals = {"mass_initial": history[0]["mass"] if history else float("nan"),
                      "mass_final": float(final["mass"])}
        summary.update({
            "steps": state.step,
            "time": state.t,
            **totals,
            "history": history,
            "snapshots": [f for _, f in self.writer.points_series] if self.writer else [],
        })
        summary["final"] = final
        summary.update(errors)
        summary_fields = optional_hook(sim, "summary_fields")
        if summary_fields is not None:
            summary.update(summary_fields(model, state, history))
        summary.update(verification.summary_fields(case, model, state, history))
        write_json(self.out / "summary.json", summary)

