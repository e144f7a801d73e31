"""The implicit (JKO) step in 3D (issue 19: "Implicit JKO in 3D ≥ 10× faster"), the fused numba
kernels against the scipy.sparse form they replace (``jko_displacement(..., reference=True)``,
the solver as it was), interleaved, the minimum of ``--repeat`` runs each (the machine is shared).

Case: Fokker–Planck in the box [−1, 1]³, V = |x|²/2, κ = 0.1, Δt = 0.25 (as
tests/verification/test_jko_fokker_planck.py in 2D), uniform start. The first ``--warm`` steps
run before the timing (numba compiles or loads its cache; the first step has no warm start), then
each of ``--steps`` successive states is solved by both paths. Prints seconds per solve
(``jko_displacement``) and per whole step (with the push-forward and reconnection that both
share), the Newton-step count, and the agreement: the largest difference of the nodal
displacements per solve, and of the densities m_p/V_p after ``--steps`` steps run by each path,
relative to their largest values.

    python benchmarks/bench_implicit_jko.py [--h 0.25] [--steps 3] [--repeat 3] [--warm 1]
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _machine import describe  # noqa: E402

import monge.solvers.mass_transport as mt  # noqa: E402
from monge.case import load_case  # noqa: E402
from monge.solvers.mass_transport.fields import density  # noqa: E402
from monge.solvers.mass_transport.implicit import jko_displacement  # noqa: E402
from monge.solvers.mass_transport.push_forward import advance  # noqa: E402


def case_for(h: float, dt: float):
    return load_case({
        "problem": "mass-transport", "dim": 3, "name": "fp3",
        "domain": {"shape": "box", "lower": [-1.0] * 3, "upper": [1.0] * 3},
        "discretization": {"h": h}, "initial": {"density": "1"},
        "physics": {"diffusivity": 0.1, "potential": "0.5*(x**2 + y**2 + z**2)"},
        "time": {"end": 100.0, "dt": dt, "scheme": "implicit"}})


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--h", type=float, default=0.25)
    ap.add_argument("--dt", type=float, default=0.25)
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--warm", type=int, default=1)
    args = ap.parse_args()
    print(describe())
    model, state = mt.init(case_for(args.h, args.dt))
    dt = args.dt
    print(f"3D Fokker–Planck, h = {args.h}, dt = {dt}: {state.nodes.shape[0]} nodes, "
          f"{state.sf.n_points} points, {state.sf.nnz} shape-function entries "
          f"({state.sf.nnz / state.sf.n_points:.0f} nodes a point)")
    for _ in range(args.warm):
        state = mt.step(model, state, dt)
    jko_displacement(model, state, dt, reference=True)  # compile / load both paths
    start = state
    best = {False: [], True: []}
    whole = []
    udiff = []
    for _ in range(args.steps):
        times = {False: [], True: []}
        u = {}
        for _ in range(args.repeat):
            for ref in (False, True):
                t0 = time.perf_counter()
                u[ref], _ = jko_displacement(model, state, dt, reference=ref)
                times[ref].append(time.perf_counter() - t0)
        u_new, u_ref = u[False], u[True]
        udiff.append(float(np.abs(u_new - u_ref).max() / np.abs(u_ref).max()))
        for ref in (False, True):
            best[ref].append(min(times[ref]))
        # the rest of the step as the driver runs it, shared by both paths: the push-forward
        # and the reconnection (range search, LME shape functions at the new positions)
        adv = []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            advance(model, state, dt, state.nodes + u_new, jko_velocity=None)
            adv.append(time.perf_counter() - t0)
        t_adv = min(adv)
        whole.append((best[False][-1] + t_adv, best[True][-1] + t_adv))
        print(f"step {state.step + 1}: {state.sf.nnz} entries; solve {best[False][-1]:.3f} s "
              f"(kernels) vs {best[True][-1]:.3f} s (scipy.sparse), "
              f"{best[True][-1] / best[False][-1]:.1f}×; push-forward and reconnection "
              f"{t_adv:.3f} s; whole step {whole[-1][0]:.3f} vs {whole[-1][1]:.3f} s, "
              f"{whole[-1][1] / whole[-1][0]:.1f}×; max |Δu|/max |u| = {udiff[-1]:.2e}")
        state = mt.step(model, state, dt)
    solve = [r / n for n, r in zip(best[False], best[True], strict=True)]
    ratios = [r / n for n, r in whole]
    print(f"solve: {min(solve):.1f}–{max(solve):.1f}× faster over the {args.steps} states; whole "
          f"step: {min(ratios):.1f}–{max(ratios):.1f}× (target 10×)")
    # the answer after a few steps, each path run on its own from the same state
    runs = {}
    for r in (False, True):
        s = start
        for _ in range(args.steps):
            u, vel = jko_displacement(model, s, dt, reference=r)
            s = advance(model, s, dt, s.nodes + u, jko_velocity=vel)
        runs[r] = density(s)
    rho_diff = float(np.abs(runs[False] - runs[True]).max() / np.abs(runs[True]).max())
    print(f"after {args.steps} steps each: max |Δρ|/max ρ = {rho_diff:.2e}; per-solve "
          f"displacements max {max(udiff):.2e} (Newton tolerance |step| ≤ 1e-9 h)")


if __name__ == "__main__":
    main()
