"""Time of the line stencil's exact closure (monge.core.lines.closure), Schur against full LU.

Usage::

    python benchmarks/bench_line_closure.py [--radius 150] [--spacing 0.32] [--support 6]
                                            [--repeat 3]

A free glide loop on the line-free scheme (monopoles ``--spacing`` apart, the map's support
``--support``: the keys of examples/frank_read_emission_line_free.toml, where a loop of
R ~ 150 a has ~3 000 monopoles and ~4.5e5 stencil entries).  The stencil is built once to
capture the two least-change systems of its closure (rows and columns; the zero sums alone),
and each is then solved by :func:`monge.core.lines.closure.least_change` both ways: with the
rows' own conditions eliminated first (``local``, the Schur complement on the columns, as the
closure calls it above ``closure.SCHUR_FROM`` non-zeros; here whatever the size) and with one
sparse LU of the whole system (``local=None``, the code before session 21).  Printed: the
minimum of ``--repeat`` times of each, the largest difference of
their corrected weights (relative to the largest weight: the systems are singular and
regularised, so the two agree to their conditioning, not bit for bit), the largest constraint
violation of each, and the whole stencil build.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

import monge.core.lines.closure as closure
import monge.solvers.dislocations as dd
from monge.case import load_case
from monge.solvers.dislocations.transport import transport_stencil

try:
    from _machine import describe
except ImportError:  # run from elsewhere
    from benchmarks._machine import describe


def loop_case(radius: float, spacing: float, support: float) -> dict:
    n = int(math.ceil(2 * math.pi * radius / spacing))
    return {"problem": "dislocations",
            "material": {"shear_modulus": 1.0, "poisson_ratio": 0.3, "core_radius": 1.0,
                         "drag": 1.0},
            "loops": [{"kind": "glide", "radius": radius, "normal": [0, 0, 1.0],
                       "burgers": [1.0, 0, 0], "monopoles": n}],
            "transport": {"scheme": "line-free", "max_spacing": 1.5 * spacing,
                          "min_spacing": 0.5 * spacing, "target_spacing": spacing,
                          "support": support, "closure_metric": 0.25},
            "time": {"end": 0}, "output": {"vtk": False, "plot": False}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--radius", type=float, default=150.0)
    ap.add_argument("--spacing", type=float, default=0.32)
    ap.add_argument("--support", type=float, default=6.0)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    print(describe())
    model, st = dd.init(load_case(loop_case(args.radius, args.spacing, args.support)))
    systems = []
    plain = closure.least_change

    def spy(C, r, W0, omega, polish=False, local=None):
        systems.append((C, r, W0, omega, polish, local))
        return plain(C, r, W0, omega, polish, local)

    closure.least_change = spy
    try:
        t0 = time.perf_counter()
        transport_stencil(model, st.x, st.b, st.xi, st.node, st.pinned, st.line)
        build = time.perf_counter() - t0
    finally:
        closure.least_change = plain
    print(f"loop R = {args.radius:g} a, {st.x.shape[0]} monopoles, support {args.support:g} a: "
          f"{systems[0][2].shape[0]} stencil entries, stencil build {build:.2f} s")
    threshold = closure.SCHUR_FROM
    for name, (C, r, W0, omega, polish, local) in zip(("rows and columns", "zero sums"),
                                                      systems, strict=False):
        times, out = {}, {}
        for way, loc in (("schur", local), ("full LU", None)):
            best = math.inf
            # the Schur solve whatever the size (the closure takes it above SCHUR_FROM)
            closure.SCHUR_FROM = 0 if way == "schur" else threshold
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                out[way] = plain(C, r, W0, omega, polish, loc)
                best = min(best, time.perf_counter() - t0)
            times[way] = best
        closure.SCHUR_FROM = threshold
        dw = np.abs(out["schur"][0] - out["full LU"][0]).max() / np.abs(out["full LU"][0]).max()
        print(f"  {name}: {C.shape[0]} conditions; Schur {times['schur']:.3f} s, full LU "
              f"{times['full LU']:.3f} s ({times['full LU'] / times['schur']:.1f}x); "
              f"violation {out['schur'][1]:.1e} / {out['full LU'][1]:.1e}; |dW| {dw:.1e}")


if __name__ == "__main__":
    main()
