"""The time loop under MPI: ``mpiexec -n R monge run CASE`` (docs/parallel.md).

Every rank validates the case and discretises it (the serial ``init``, the same on every
rank), RCB splits the material points, and each rank steps its share (:class:`Part`). Rank 0
holds the output folder's lock, writes ``summary.json`` (global diagnostics, ``ranks``) and
the ``.pvtu``/``.pvd`` collections; each rank writes its pieces and its checkpoint
``checkpoint_rank<k>.h5``, which ``--restart`` reads back on the same rank count.

Supported: ``problem = "mass-transport"`` with ``[time] scheme = "explicit"``, lumped mass, in a
volume (1D, 2D, 3D), and ``problem = "flow"`` with one body (:mod:`monge.parallel.flow`).
Anything else is refused on every rank before any work (exit 2, naming the key): the other
families, the implicit scheme, the consistent mass, mass on a surface, and in flow contact,
several bodies, fracture, membranes, mesh bodies, FLIP and wall friction are serial only in
this version.
"""

from __future__ import annotations

import json
import math
import signal
import sys
import time
import traceback
from pathlib import Path
from typing import Any

import numba
import numpy as np

from monge import rundir
from monge._version import __version__
from monge.core.threads import serial_for
from monge.errors import CaseError, Interrupted, MongeError, NumericalError
from monge.parallel.collective import Collective
from monge.signals import StopSignals

__all__ = ["CHECKPOINT", "main_run", "run_parallel", "supported"]

CHECKPOINT = "checkpoint_rank{rank}.h5"


def supported(case: Any, ranks: int) -> None:
    """Refuse (CaseError naming the key) what MPI does not run yet."""
    if case.problem == "flow":
        from monge.parallel.flow import unsupported

        bad = unsupported(case)
        if bad is not None:
            raise CaseError(bad[0], f"{bad[1]} does not run under MPI yet ({ranks} ranks); "
                                    "run it on one rank")
        return
    if case.problem != "mass-transport":
        raise CaseError("problem", f"{case.problem!r} does not run under MPI yet ({ranks} "
                                   "ranks): only 'mass-transport' with the explicit scheme "
                                   "and 'flow' do; run it on one rank")
    if getattr(case, "on_surface", False):
        raise CaseError("domain.shape", "mass on a surface does not run under MPI yet; run it "
                                        "on one rank")
    if getattr(case.domain, "shape", None) == "mesh":
        # the mesh domain's wall projection is global over its boundary faces
        raise CaseError("domain.mesh", "a domain from a mesh does not run under MPI yet; run "
                                       "it on one rank")
    if case.time.scheme != "explicit":
        raise CaseError("time.scheme", f"{case.time.scheme!r} does not run under MPI yet "
                                       "(the implicit JKO step is one global minimisation); "
                                       "take 'explicit' or run on one rank")
    if case.discretization.mass != "lumped":
        raise CaseError("discretization.mass", "the consistent mass does not run under MPI "
                                               "yet; take 'lumped' or run on one rank")


class _ParallelRun:
    def __init__(self, comm, case, out: Path, restart: bool, quiet: bool):
        from monge.case import resolved
        from monge.driver import _environment

        self.comm, self.case, self.out, self.restart, self.quiet = (comm, case, out, restart,
                                                                     quiet)
        self.rank, self.ranks = comm.Get_rank(), comm.Get_size()
        self.g = Collective(comm)
        self.wall0 = time.perf_counter()
        self.part = None
        self.history: list[dict] = []
        self.points_series: list[tuple[float, str]] = []
        self.nodes_series: list[tuple[float, str]] = []
        self.summary = {"name": case.name, "problem": case.problem, "version": __version__,
                        "case": case.data, "resolved": resolved(case),
                        "case_dir": getattr(case, "base", None),
                        "environment": {**_environment(), "ranks": self.ranks},
                        "ranks": self.ranks, "status": "running"}

    # ------------------------------------------------------------------ start
    def _read_checkpoint(self) -> tuple[dict, dict]:
        from monge.driver import read_restart
        from monge.output import read_checkpoint

        with self.g.section():
            if self.rank == 0:
                first = self.out / CHECKPOINT.format(rank=0)
                if not first.is_file():
                    serial = (self.out / "checkpoint.h5").is_file()
                    raise CaseError("--restart", f"no {first.name} in {self.out}" + (
                        ": checkpoint.h5 was written by a serial run, restart it on 1 rank"
                        if serial else ""))
                _, attrs = read_checkpoint(first)
                was = int(attrs.get("ranks", 0))
                if was != self.ranks:
                    raise CaseError("--restart", f"the checkpoint in {self.out} was written on "
                                                 f"{was} ranks; restart it on {was} ranks, not "
                                                 f"{self.ranks}")
        with self.g.section():
            arrays, attrs = read_restart(self.out / CHECKPOINT.format(rank=self.rank),
                                         self.case)
        return arrays, attrs

    def start(self, max_steps: int, checkpoint: tuple[dict, dict] | None = None) -> None:
        from monge.parallel.decomposition import rcb
        from monge.parallel.part import Part, check_split
        from monge.registry import FAMILIES, load

        case = self.case
        with self.g.section():
            if case.time.dt is not None:
                self._check_steps(case.time.dt, max_steps, 0.0)
            sim = load(FAMILIES[case.problem].solver)
            model, state = sim.init(case, consume_states=False)
            labels, tree = rcb(state.points, self.ranks)
            check_split(labels, tree.assign(state.nodes), self.ranks)
            self.total_points = int(state.points.shape[0])
            self.total_nodes = int(state.nodes.shape[0])
            if case.problem == "flow":
                from monge.parallel.flow import FlowPart as Part
            self.part = Part(self.comm, model)
            if hasattr(self.part, "on_abort"):
                self.part.on_abort = self.failed_alone
        if checkpoint is None:
            with self.g.section():
                self.part.start(state, labels, tree)
        else:
            from monge.driver import _attr

            arrays, attrs = checkpoint
            self.part.restore(arrays, attrs)
            self.history = json.loads(_attr(attrs, "history"))
            self.points_series = [tuple(e) for e in json.loads(_attr(attrs, "points_series"))]
            self.nodes_series = [tuple(e) for e in json.loads(_attr(attrs, "nodes_series"))]
            self.summary["restarted_from"] = {"step": self.part.state.step,
                                              "time": self.part.state.t}
        del state
        if serial_for(self.part.state.points.shape[0]):  # per rank (core.threads)
            numba.set_num_threads(1)
        self.summary["environment"]["threads"] = numba.get_num_threads()
        with self.g.section():
            if self.rank == 0:
                from monge.parallel.pieces import remove_stale

                keep = {f for _, f in self.points_series + self.nodes_series}
                keep |= {f.replace(".pvtu", f"_r{r}.vtu") for f in keep
                         for r in range(self.ranks)}
                remove_stale(self.out, case.name, keep)
        if checkpoint is None:
            self.snapshot()

    def _check_steps(self, dt: float, max_steps: int, t: float) -> None:
        n = (self.case.time.end - t) / dt
        if n > max_steps:
            key = "time.dt" if self.case.time.dt is not None else "time.end"
            raise CaseError(key, f"about {n:.3g} steps of {dt:.3g} to reach time.end = "
                            f"{self.case.time.end:g}, more than --max-steps {max_steps}")

    # ------------------------------------------------------------------ loop
    def next_dt(self) -> float:
        case, st = self.case, self.part.state
        end = case.time.end
        dt = case.time.dt if case.time.dt is not None else self.part.stable_dt()
        if not (dt > 0 and math.isfinite(dt)):
            dt = end - st.t
        if end - st.t < 1.01 * dt:
            dt = end - st.t
        return dt

    def loop(self, max_steps: int, signals=None) -> None:
        """The serial driver's loop; a SIGINT or SIGTERM on any rank stops every rank at the
        next step boundary, after a snapshot (and checkpoint) there."""
        from mpi4py import MPI

        end, every = self.case.time.end, self.case.output.every
        part = self.part
        last_snap = part.state.step
        first = True
        while part.state.t < end * (1 - 1e-12) and end - part.state.t > 1e-15:
            dt = self.next_dt()
            with self.g.section():
                if first:
                    self._check_steps(dt, max_steps, part.state.t)
                    first = False
                if part.state.step >= max_steps:
                    raise NumericalError(f"{part.state.step} steps without reaching time.end "
                                         f"(--max-steps {max_steps}); t = {part.state.t:.6g}, "
                                         f"dt = {dt:.3g}")
            part.step(dt)
            got = 0 if signals is None or signals.received is None else (
                128 + getattr(signal, signals.received).value)
            got = self.comm.allreduce(got, op=MPI.MAX)
            if part.state.step % every == 0 or got:
                self.snapshot()
                last_snap = part.state.step
            if got:
                name = signal.Signals(got - 128).name
                raise Interrupted(name, got, f"interrupted by {name} at step "
                                  f"{part.state.step}, t = {part.state.t:.6g}; last checkpoint "
                                  f"{self.out / CHECKPOINT.format(rank=self.rank)}")
        if last_snap != part.state.step:
            self.snapshot()

    # ------------------------------------------------------------------ output
    def snapshot(self) -> None:
        from monge.driver import CHECKPOINT_FORMAT
        from monge.output import jsonable, write_checkpoint
        from monge.parallel.pieces import write_collection, write_piece

        part, case = self.part, self.case
        st = part.state
        with self.g.section():
            # with the serial index of each point and node, so that monge.open puts the
            # pieces back in the serial order (results.Snapshot.global_id)
            pf, nf = part.output_fields()
            for k, v in pf.items():
                if not np.all(np.isfinite(v)):
                    raise NumericalError(f"non-finite '{k}' at step {st.step}, t = {st.t:.6g}")
            own = part.owned
        diag = part.diagnostics()
        self.history.append({"step": st.step, "time": st.t, **diag})
        k = len(self.points_series)
        with self.g.section():
            if case.output.vtk:
                write_piece(self.out, case.name, k, self.rank, st.points, pf)
                write_piece(self.out, f"{case.name}_nodes", k, self.rank, st.nodes[own], nf)
        with self.g.section():
            if case.output.vtk:
                if self.rank == 0:
                    write_collection(self.out, case.name, k, self.ranks, st.t, pf,
                                     self.points_series)
                    write_collection(self.out, f"{case.name}_nodes", k, self.ranks, st.t, nf,
                                     self.nodes_series)
                else:  # every rank keeps the series, for its checkpoint
                    self.points_series.append((st.t, f"{case.name}_{k}.pvtu"))
                    self.nodes_series.append((st.t, f"{case.name}_nodes_{k}.pvtu"))
            arrays, attrs = part.checkpoint_arrays()
            dumps = lambda v: json.dumps(v, default=jsonable)  # noqa: E731
            write_checkpoint(self.out / CHECKPOINT.format(rank=self.rank), arrays, {
                **attrs, "version": __version__, "case": case.data,
                "format": CHECKPOINT_FORMAT, "history": dumps(self.history),
                "points_series": dumps(self.points_series),
                "nodes_series": dumps(self.nodes_series)})

    def plot(self) -> None:
        """The family's plot of the final state, drawn by rank 0 from the points of every
        rank (gathered in global order)."""
        from types import SimpleNamespace

        from monge.registry import FAMILIES, load

        st = self.part.state
        if hasattr(self.part, "gathered"):  # flow: the whole state, in the serial order
            whole = self.part.gathered()
            with self.g.section():
                plotting = FAMILIES[self.case.problem].plotting
                if self.rank == 0 and plotting is not None:
                    load(plotting).plot(self.part.gmodel, whole, self.summary,
                                        self.out / f"{self.case.name}.png")
            return
        every = self.comm.gather((self.part.pgid, st.points, st.mass, st.volume), root=0)
        with self.g.section():
            plotting = FAMILIES[self.case.problem].plotting
            if self.rank == 0 and plotting is not None:
                order = np.argsort(np.concatenate([e[0] for e in every]))
                gathered = SimpleNamespace(
                    t=st.t, step=st.step,
                    **{k: np.concatenate([e[i] for e in every])[order]
                       for i, k in ((1, "points"), (2, "mass"), (3, "volume"))})
                load(plotting).plot(self.part.gmodel, gathered, self.summary,
                                    self.out / f"{self.case.name}.png")

    def failed_alone(self, error: str) -> None:
        """summary.json of a run that one rank must abort (no collective call): ``failed``
        with the error, the steps done and the history and snapshots written so far, which
        every rank holds alike (the diagnostics are global sums)."""
        from monge.output import write_json

        st = self.part.state
        final = self.history[-1] if self.history else {}
        write_json(self.out / "summary.json", {
            **self.summary, "status": "failed", "error": error, "failed_on_rank": self.rank,
            "wall_time_s": time.perf_counter() - self.wall0, "steps": st.step, "time": st.t,
            "mass_initial": self.history[0]["mass"] if self.history else float("nan"),
            "mass_final": float(final.get("mass", float("nan"))), "history": self.history,
            "snapshots": [f for _, f in self.points_series],
            "final": {k: v for k, v in final.items() if k not in ("step", "time")}})

    def finish(self, status: str, error: str | None = None) -> dict:
        from monge.output import write_json

        s = self.summary
        s.update({"status": status, "wall_time_s": time.perf_counter() - self.wall0})
        if error:
            s["error"] = error
        part = self.part
        if part is None or not hasattr(part, "state"):
            if self.rank == 0:
                s.update({"steps": 0, "history": [], "snapshots": []})
                write_json(self.out / "summary.json", s)
            return s
        final = part.diagnostics() if status != "failed" else (
            self.history[-1] if self.history else {})
        final = {k: v for k, v in final.items() if k not in ("step", "time")}
        pc, nc, halo = part.counts()
        halos = self.comm.gather(halo, root=0)
        st = part.state
        s.update({"steps": st.step, "time": st.t,
                  "mass_initial": self.history[0]["mass"] if self.history else float("nan"),
                  "mass_final": float(final.get("mass", float("nan"))),
                  "history": self.history,
                  "snapshots": [f for _, f in self.points_series],
                  "final": final,
                  "parallel": {"ranks": self.ranks, "points": self.total_points,
                               "nodes": self.total_nodes, "points_per_rank": pc,
                               "nodes_per_rank": nc, "halo_nodes_per_rank": halos,
                               "verlet_builds": part.builds, "rebalances": part.rebalances}})
        if "l1_error" in final:
            s["l1_error"] = final["l1_error"]
        if hasattr(part, "summary_fields"):  # flow: the serial summary's end-of-run fields
            s.update(part.summary_fields(self.history))
        if hasattr(part, "relayouts"):
            s["parallel"]["relayouts"] = part.relayouts
        if self.rank == 0:
            write_json(self.out / "summary.json", s)
        return s


def run_parallel(case_path, comm: Any, out=None, overrides=(), quiet: bool = True,
                 restart: bool = False, max_steps: int | None = None) -> dict:
    """Run a case on every rank of ``comm`` (the summary on every rank; rank 0 writes it).

    Raises :class:`~monge.errors.MongeError` on every rank together (CaseError: exit 2,
    NumericalError: exit 3)."""
    from monge.case import load_case
    from monge.driver import MAX_STEPS
    from monge.output import write_json

    g = Collective(comm)
    rank = comm.Get_rank()
    max_steps = MAX_STEPS if max_steps is None else max_steps
    with g.section():
        case = load_case(case_path, overrides)
        supported(case, comm.Get_size())
        if max_steps < 1:
            raise CaseError("--max-steps", f"must be at least 1, got {max_steps}")
    out = Path(out) if out is not None else Path("out") / case.name
    lock = None
    with g.section():
        if rank == 0:
            out = rundir.prepare(out)
            lock = rundir.Lock(out)
            lock.__enter__()
            rundir.clear_temporaries(out)
    threads = numba.get_num_threads()
    try:
        r = _ParallelRun(comm, case, out, restart, quiet)
        # A refused restart leaves the folder's summary (the run it would continue) alone.
        checkpoint = r._read_checkpoint() if restart else None
        with g.section():
            if rank == 0:
                write_json(out / "summary.json", {**r.summary, "steps": 0})
        try:
            with StopSignals() as signals:
                r.start(max_steps, checkpoint)
                r.loop(max_steps, signals)
        except Interrupted as exc:
            r.finish("interrupted", str(exc))
            raise
        except MongeError as exc:
            r.finish("failed", str(exc))
            raise
        summary = r.finish("completed")
        if case.output.plot:
            r.plot()
        return summary
    finally:
        numba.set_num_threads(threads)
        if lock is not None:
            lock.__exit__(None, None, None)


def main_run(args) -> int:
    """``monge run`` under ``mpiexec`` (called by :mod:`monge.cli`): the exit code of every
    rank; errors are printed once, by rank 0."""
    try:
        from mpi4py import MPI
    except ImportError:
        print("monge: error: mpiexec: running on several ranks needs mpi4py "
              "(python -m pip install 'monge[mpi]')", file=sys.stderr)
        return 2
    comm = MPI.COMM_WORLD
    rank = comm.Get_rank()
    out = args.out
    if isinstance(args.restart, str):
        out = args.restart if out is None or Path(out) == Path(args.restart) else out
    try:
        if isinstance(args.restart, str) and args.out is not None and (
                Path(args.out) != Path(args.restart)):
            raise CaseError("--restart", f"names {args.restart}, but --out is {args.out}")
        s = run_parallel(args.case, comm, out=out, overrides=args.overrides,
                         quiet=args.quiet, restart=bool(args.restart),
                         max_steps=args.max_steps)
    except MongeError as exc:
        if rank == 0:
            msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            print(f"monge: error: {msg}", file=sys.stderr)
        return exc.exit_code
    except BaseException as exc:  # noqa: BLE001
        if getattr(exc, "_monge_collective", False):
            if rank == 0:
                traceback.print_exc()
            return 1
        # An error outside a collective section: the other ranks may be waiting in a
        # collective call, so stop them all rather than hang.
        traceback.print_exc()
        sys.stderr.flush()
        comm.Abort(1)
        return 1
    if rank == 0 and not args.quiet:
        extra = f", L1 error {s['l1_error']:.3e}" if "l1_error" in s else ""
        print(f"{s['name']}: {s['steps']} steps to t = {s['time']:.6g} in "
              f"{s['wall_time_s']:.2f} s on {s['ranks']} ranks{extra}; output in "
              f"{out or Path('out') / s['name']}")
    return 0
