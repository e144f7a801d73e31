"""The dynamic activation stress of a Frank-Read source, line-free against line-based (issue 18,
"Agreement with the line-based scheme": within 2 %).

Usage::

    python benchmarks/bench_frank_read_activation.py [--schemes line-based,line-free]
        [--factors 1.06,1.10 | --bisect] [--bracket-line-based 1.06,1.10]
        [--bracket-line-free 1.00,1.06] [--width 0.01] [--spacing 0.68|0.5]
        [--dt-max 60] [--rest-fraction 1e-3] [--max-steps 400] [--max-wall 170]
        [--max-runs N] [--log runs.jsonl] [--ignore-code] [--patch-collapse] [--trace N]
        [--spacing-line-free 0.4] [--support S] [--resync R] [--smooth S] [--closure-metric P]

The figures of docs/dislocations.md ("Activation stress against the line-based scheme") came
from single runs of a few minutes each into one log, e.g.::

    NUMBA_NUM_THREADS=1 python benchmarks/bench_frank_read_activation.py \
        --schemes line-based --factors 1.07,1.08 --dt-max 30 --max-steps 3000 \
        --max-wall 500 --log runs.jsonl
    ... --schemes line-free --factors 0.80,0.95,1.06,1.10 --max-wall 200 --log runs.jsonl
    ... --schemes line-free --spacing 0.5 --factors 0.95,1.06,1.08,1.10 --patch-collapse ...

and ``--bisect --ignore-code --log runs.jsonl`` then prints the brackets from the log (the
hash of the code changes with every edit of the package, also of switches that are off).

The source of docs/dislocations.md "Frank-Read source": L = 40 a, screw (b along the segment),
on the plane z = 0 under the resolved shear tau = factor x tau_HL (the Hirth & Lothe
line-tension estimate with the core line tension, monge.verification.dislocations), the
default spacing (53 source monopoles, rounded up to 61: 0.68 a) or 0.5 a (``--spacing 0.5``:
``max_spacing`` 0.6, ``min_spacing`` 0.2, ``target_spacing`` 0.4, 85 source monopoles), steps
dt = min(60, 0.8 a / v_max) (v_max over the free monopoles, as in the tests; ``--dt-max 30``:
min(30, ...), which the line-based scheme needs near its threshold, where at 60 its line
roughens after ~100 steps in the bottleneck), output off, the solver's own step (``dd.step``)
in a loop that looks at the line after every step.  ``--patch-collapse`` only tags the runs:
it was a measurement patch giving each removed cluster's content to the monopole nearest to
it (the solver's version then put the line of pieces torn off next to both pins onto the
apex), and since session 11 ``measure.remove_collapsed`` does that itself.

The verdict of every run is that of :class:`monge.verification.dislocations.SourceActivation`
(the apex criterion, the same on both schemes: *activated*, *at rest* or *runaway*; see its
docstring), and *undecided* when none is reached by ``--max-steps`` steps or ``--max-wall``
seconds (or the step failed: ``failed``).  The apex is the free monopole farthest from the pin
segment; v_max is not used, because on the line-free scheme it is that of the monopoles next to
the pins, which over-turn (docs/dislocations.md "the pinned corner").

Each run stops as soon as it is decided.  ``--bisect`` halves each scheme's bracket [at rest,
activated] until it is at most ``--width`` tau_HL wide (runs the ends first unless the log
already decides them; an end that comes out the other way widens the bracket by its width).
``--log FILE`` keeps every run (one JSON object a line) and reuses the decided ones of the same
scheme, spacing, factor, criterion and code, so that a bisection can go on across commands of
a few minutes each.  At the end: the machine line, every run (tau / tau_HL, verdict, steps, h /
L and apex speed / (M tau b) at the end, the bottleneck: the smallest apex speed and its h),
each scheme's bracket and the relative difference of the two thresholds against 2 %, decided
when the whole range that the brackets allow lies on one side of 2 %.  The code of
``monge/solvers/dislocations`` is identified by a hash of its sources, printed and logged with
every run.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import signal
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import _machine  # noqa: E402

import monge.solvers.dislocations as dd  # noqa: E402
from monge.case import load_case  # noqa: E402
from monge.errors import NumericalError  # noqa: E402
from monge.verification.dislocations import (  # noqa: E402
    SOURCE_LENGTH,
    SOURCE_MATERIAL,
    SourceActivation,
    frank_read_source_case,
)

L = SOURCE_LENGTH
TAU_HL = frank_read_source_case(1.0)[1]  # screw, mu = b = a = 1
MOBILITY = 1.0 / SOURCE_MATERIAL["drag"]
SPACINGS = {  # name: (source monopoles, [transport] keys)
    "0.68": (53, {}),
    "0.5": (80, {"max_spacing": 0.6, "min_spacing": 0.2, "target_spacing": 0.4}),
    "0.4": (100, {"max_spacing": 0.48, "min_spacing": 0.16, "target_spacing": 0.32}),
}
ACTIVE_H, REST_H = SourceActivation.ACTIVE_H, SourceActivation.REST_H  # x L
RUNAWAY, SMOOTH_STEPS = SourceActivation.RUNAWAY, SourceActivation.SMOOTH_STEPS
PATCH = "+patch-collapse"  # the code tag of runs with --patch-collapse
CRITERION = 3  # logged with each run; runs of an earlier "at rest" rule are not reused (the
# "activated" rule has not changed since the first logged runs, which carry no number)


def code_hash() -> str:
    """A hash of the sources of the dislocation solver and of monge.core.lines: which code a
    logged run is from."""
    import monge.solvers.dislocations as pkg

    root = Path(pkg.__file__).parent
    h = hashlib.sha256()
    for f in sorted(root.glob("*.py")) + sorted((root.parents[1] / "core" / "lines").glob("*.py")):
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:12]


def source_case(scheme: str, factor: float, spacing: str, support: float | None = None,
                resync: float = 0.0, smooth: float = 0.0, closure_metric: float = 1.0) -> dict:
    monopoles, extra = SPACINGS[spacing]
    transport = dict(extra)
    if support is not None:
        transport["support"] = support
    if resync:
        transport["resync"] = resync
    if smooth:
        transport["smooth"] = smooth
    if closure_metric != 1.0:
        transport["closure_metric"] = closure_metric
    return frank_read_source_case(factor, scheme, monopoles, transport)[0]


class _WallTime(Exception):
    pass


def _wall_time(signum, frame):
    raise _WallTime


def run_source(scheme: str, factor: float, spacing: str = "0.68", rest_fraction: float = 1e-3,
               max_steps: int = 400, max_wall: float = 170.0, trace: int = 0,
               dt_max: float = 60.0, support: float | None = None, resync: float = 0.0,
               smooth: float = 0.0, closure_metric: float = 1.0) -> dict:
    """One run to its verdict by the apex criterion (module docstring); ``support``,
    ``resync``, ``smooth`` and ``closure_metric`` set those keys of ``[transport]``
    (line-free)."""
    tau = factor * TAU_HL
    vref = MOBILITY * tau  # M tau b, b = 1
    model, st = dd.init(load_case(source_case(scheme, factor, spacing, support, resync, smooth,
                                              closure_metric)))
    t0 = time.perf_counter()
    watch = SourceActivation(((0, -0.5 * L, 0), (0, 0.5 * L, 0)), vref, rest_fraction)
    vmax, verdict = tau, "undecided"
    # a step in substeps can take minutes: the wall limit interrupts it (the state is that of
    # the last completed step)
    old = signal.signal(signal.SIGALRM, _wall_time)
    signal.setitimer(signal.ITIMER_REAL, max_wall)
    try:
        for n in range(1, max_steps + 1):
            dt = min(dt_max, 0.8 / vmax)
            try:
                st = dd.step(model, st, dt)
            except NumericalError as exc:
                verdict = f"failed ({str(exc)[:60]})"
                break
            vmax = float(np.max(np.linalg.norm(st.velocity[~st.pinned], axis=1)))
            done = watch.observe(st.x, st.velocity, st.pinned, dt)
            if trace and n % trace == 0:
                print(f"    step {n:4d} dt {dt:6.2f} h {watch.h / L:.4f} L  apex v "
                      f"{watch.v / vref:.3e}  dh/dt {watch.rate / vref:.3e}  v_max "
                      f"{vmax / vref:.3e} M tau b", flush=True)
            if done:
                verdict = done
                break
    except _WallTime:
        pass
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
    d = dd.diagnostics(model, st)
    return {"scheme": scheme, "spacing": spacing, "support": support, "resync": resync,
            "smooth": smooth, "closure_metric": closure_metric,
            "factor": round(factor, 6), "dt_max": dt_max,
            "criterion": CRITERION,
            "rest_fraction": rest_fraction, "verdict": verdict, "steps": int(st.step),
            "t": float(st.t), "h_over_L": watch.h / L, "v_over_Mtaub": watch.v / vref,
            "h_end_over_L": watch.h_end / L, "dhdt_over_Mtaub": watch.rate / vref,
            "vmin_over_Mtaub": watch.v_min / vref,
            "h_at_vmin_over_L": watch.h_at_min / L, "substeps": int(d["substeps"]),
            "monopoles": int(st.x.shape[0]), "removed": int(st.totals.removed),
            "drift": float(d["burgers_content_drift"]),
            "closedness": float(d["closedness_residual"]),
            "wall_s": time.perf_counter() - t0, "code": code_hash()}


def read_log(path: str | None) -> list[dict]:
    if not path or not os.path.exists(path):
        return []
    with open(path) as f:
        return [json.loads(line) for line in f if line.strip()]


def key(r: dict, ignore_code: bool = False) -> tuple:
    """What a logged run must share with this command to be reused: scheme, spacing,
    criterion, step rule and code (with ``ignore_code``: only whether it ran with the patch)."""
    return (r["scheme"], r["spacing"], r.get("support"), r.get("resync", 0.0),
            r.get("smooth", 0.0), r.get("closure_metric", 1.0), r["rest_fraction"],
            r.get("dt_max", 60.0),
            r["code"].endswith(PATCH) if ignore_code else r["code"])


def current(r: dict) -> bool:
    """Decided by the present criterion (an "activated" verdict by any logged one)."""
    return r["verdict"] == "activated" or (r["verdict"] == "at rest"
                                           and r.get("criterion") == CRITERION)


def decided(runs: list[dict], k: tuple, ignore_code: bool = False) -> dict:
    """{factor: verdict} of the runs of key k decided by the present criterion."""
    return {r["factor"]: r["verdict"] for r in runs if key(r, ignore_code) == k and current(r)}


def bracket(verdicts: dict) -> tuple[float, float]:
    """(largest factor at rest below the smallest activated one, smallest activated one)."""
    act = [f for f, v in verdicts.items() if v == "activated"]
    hi = min(act) if act else math.inf
    rest = [f for f, v in verdicts.items() if v == "at rest" and f < hi]
    return (max(rest) if rest else -math.inf), hi


def print_run(r: dict) -> None:
    extra = "" if r.get("support") is None else f" support {r['support']:g}"
    extra += f" resync {r['resync']:g}" if r.get("resync") else ""
    extra += f" smooth {r['smooth']:g}" if r.get("smooth") else ""
    extra += (f" closure_metric {r['closure_metric']:g}"
              if r.get("closure_metric", 1.0) != 1.0 else "")
    print(f"  {r['scheme']:10s} spacing {r['spacing']:4s}{extra} tau = {r['factor']:.4f} tau_HL: "
          f"{r['verdict']:9s} steps {r['steps']:4d} (t = {r['t']:8.1f}, {r['substeps']} "
          f"substeps), h = {r['h_over_L']:.3f} L, apex v = {r['v_over_Mtaub']:.2e} M tau b "
          f"(h_end {r['h_end_over_L']:.3f} L; bottleneck v {r['vmin_over_Mtaub']:.2e} at "
          f"h = {r['h_at_vmin_over_L']:.3f} L), M = {r['monopoles']} ({r.get('removed', 0)} "
          f"removed), drift "
          f"{r['drift']:.1e}, closedness {r['closedness']:.1e}, {r['wall_s']:.0f} s "
          f"[code {r['code']}]", flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--schemes", default="line-based,line-free")
    ap.add_argument("--factors", default="", help="tau / tau_HL to run (comma-separated)")
    ap.add_argument("--bisect", action="store_true")
    ap.add_argument("--bracket-line-based", default="1.06,1.10")
    ap.add_argument("--bracket-line-free", default="1.00,1.06")
    ap.add_argument("--width", type=float, default=0.01)
    ap.add_argument("--spacing", default="0.68", choices=sorted(SPACINGS))
    ap.add_argument("--spacing-line-free", default=None, choices=sorted(SPACINGS),
                    help="the line-free scheme's spacing (default: --spacing)")
    ap.add_argument("--support", type=float, default=None,
                    help="line-free: transport.support (default: the solver's)")
    ap.add_argument("--resync", type=float, default=0.0,
                    help="line-free: transport.resync (default 0: off)")
    ap.add_argument("--smooth", type=float, default=0.0,
                    help="line-free: transport.smooth (default 0: off)")
    ap.add_argument("--closure-metric", type=float, default=1.0,
                    help="line-free: transport.closure_metric (default 1)")
    ap.add_argument("--rest-fraction", type=float, default=1e-3)
    ap.add_argument("--max-steps", type=int, default=400)
    ap.add_argument("--max-wall", type=float, default=170.0,
                    help="seconds per run before it is left undecided")
    ap.add_argument("--max-runs", type=int, default=1000, help="new runs in this command")
    ap.add_argument("--log", default=None)
    ap.add_argument("--patch-collapse", action="store_true",
                    help="tag line-free runs as those of the per-cluster removal (the "
                    "measurement patch of session 11, now the solver's own remove_collapsed)")
    ap.add_argument("--ignore-code", action="store_true",
                    help="reuse logged runs of another version of the solver's code")
    ap.add_argument("--trace", type=int, default=0, help="print every N-th step")
    ap.add_argument("--dt-max", type=float, default=60.0, help="dt = min(DT_MAX, 0.8 a / v_max)")
    args = ap.parse_args(argv)
    print(_machine.describe())
    code = code_hash() + (PATCH if args.patch_collapse else "")
    print(f"tau_HL = {TAU_HL:.6g} mu (L = {L:g} a, screw); monge/solvers/dislocations "
          f"code {code}; criterion {CRITERION}: activated at h >= {ACTIVE_H} L with the apex "
          f"speed rising; at rest with the apex speed and dh/dt below {args.rest_fraction:g} "
          f"M tau b, falling smoothly for {SMOOTH_STEPS} steps, h and h + v/lambda < {REST_H} "
          f"L; runaway above {RUNAWAY:g} M tau b", flush=True)
    log = read_log(args.log)
    schemes = [s for s in args.schemes.split(",") if s]
    runs_left = [args.max_runs]
    patch = PATCH if args.patch_collapse else ""

    def tag(scheme: str) -> str:
        return patch if scheme == "line-free" else ""

    def opts(scheme: str) -> tuple:  # (spacing, support, resync, smooth, closure_metric)
        if scheme == "line-free":
            return (args.spacing_line_free or args.spacing, args.support, args.resync,
                    args.smooth, args.closure_metric)
        return args.spacing, None, 0.0, 0.0, 1.0

    def mykey(scheme: str) -> tuple:  # the code as it is now (another engineer may edit it)
        return (scheme, *opts(scheme), args.rest_fraction, args.dt_max,
                bool(tag(scheme)) if args.ignore_code else code_hash() + tag(scheme))

    def one(scheme: str, factor: float) -> dict:
        runs_left[0] -= 1
        spacing, support, resync, smooth, metric = opts(scheme)
        r = run_source(scheme, factor, spacing, args.rest_fraction, args.max_steps,
                       args.max_wall, args.trace, args.dt_max, support, resync, smooth, metric)
        r["code"] += tag(scheme)
        print_run(r)
        log.append(r)
        if args.log:
            with open(args.log, "a") as f:
                f.write(json.dumps(r) + "\n")
        return r

    for scheme in schemes:
        for f in [float(s) for s in args.factors.split(",") if s]:
            one(scheme, f)
        if not args.bisect:
            continue
        lo, hi = (float(s) for s in getattr(args, "bracket_" + scheme.replace("-", "_"))
                  .split(","))
        while runs_left[0] > 0:
            known = decided(log, mykey(scheme), args.ignore_code)
            b_lo, b_hi = bracket(known)
            if not math.isfinite(b_hi):  # no activated run yet: the upper end, or above
                f = hi if hi not in known else max(known) + (hi - lo)
            elif not math.isfinite(b_lo):  # no run at rest below it: the lower end, or below
                f = lo if lo < b_hi and lo not in known else min(known) - (hi - lo)
            elif b_hi - b_lo <= args.width * (1 + 1e-9):
                break
            else:
                f = round(0.5 * (b_lo + b_hi), 6)
            if f in known:  # not expected: a verdict already there that the bracket ignores
                break
            r = one(scheme, f)
            if r["verdict"] not in ("activated", "at rest"):
                print(f"  {scheme}: run at {f:.4f} undecided, bisection stopped")
                break

    print("\nruns (this criterion and code):")
    brackets = {}
    for scheme in schemes:
        mine = [r for r in log if key(r, args.ignore_code) == mykey(scheme)]
        for r in sorted(mine, key=lambda r: r["factor"]):
            print_run(r)
            if r["verdict"] == "at rest" and not current(r):
                print("      (an earlier rule for 'at rest': not used)")
        known = decided(log, mykey(scheme), args.ignore_code)
        brackets[scheme] = bracket(known)
        odd = sorted(f for f, v in known.items() if v == "at rest" and f > brackets[scheme][1])
        if odd:
            print(f"  {scheme}: at rest above its lowest activated run, at {odd} (not monotone)")
    print()
    for scheme, (lo, hi) in brackets.items():
        width = (f"width {hi - lo:.4f}, {100 * (hi / lo - 1):.2f} %"
                 if math.isfinite(lo) and math.isfinite(hi) else "not closed")
        print(f"bracket {scheme:10s}: at rest at {lo:.4f}, activated at {hi:.4f} tau_HL "
              f"({width})")
    if {"line-based", "line-free"} <= brackets.keys():
        (a_lo, a_hi), (b_lo, b_hi) = brackets["line-free"], brackets["line-based"]
        if all(math.isfinite(x) for x in (a_lo, a_hi, b_lo, b_hi)):
            mid = (a_lo + a_hi) / (b_lo + b_hi) - 1
            rng = (a_lo / b_hi - 1, a_hi / b_lo - 1)
            if rng[0] >= -0.02 and rng[1] <= 0.02:
                word = "within 2 % (decided)"
            elif rng[1] < -0.02 or rng[0] > 0.02:
                word = "differ by more than 2 % (decided)"
            else:
                word = "not decided by these brackets"
            print(f"threshold line-free / line-based - 1 = {100 * mid:+.2f} % (midpoints), "
                  f"between {100 * rng[0]:+.2f} % and {100 * rng[1]:+.2f} %: {word}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
