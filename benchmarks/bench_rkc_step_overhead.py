"""The RKC step's own cost beyond its force evaluations (issue 15; benchmarks/README.md,
"Session 10").

The step size is capped at ``T / M`` (``rkc.MIN_STEPS_PER_CYCLE = M``, default 200 000,
50 000, 20 000 in turn, each in its own process) so that steps are short and many; a
stretch of 1/40 cycle (ω = 1e-4, γ0 = 0.01, atol 1e-8, after a first stretch from rest)
is timed through the engine's chunk (best of 3) and its accepted + rejected steps and
force evaluations are counted. With an Euler step of the same packing as the cost of one
evaluation, ``overhead = t_step − (evaluations per step) × t_Euler``. Run on one core
with one XLA thread::

    XLA_FLAGS="--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1" \\
        taskset -c 0 python benchmarks/bench_rkc_step_overhead.py --packing results/medium/packings_N1000.h5
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time


def one(packing: str, cap: int) -> dict:
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    import jax

    from jamshear.dynamics import rkc

    rkc.MIN_STEPS_PER_CYCLE = cap  # read when the stepper is built
    import bench_integrators as B
    from jamshear import accumulate as A
    from jamshear import engine as EN
    from jamshear import oscillatory as R

    omega = 1e-4
    s0, system, lp = B.setup(B.load_packing(packing), 0.01)
    cfg = R.make_config(0.01, omega, samples=1, dt=0.05, cycles=1, integrator="rkc",
                        atol=1e-8)
    osc = R.oscillation(omega, 0.05, 1)
    n, dte = osc.steps_per_cycle, osc.dt_eff
    state = EN.chunk_stepper(n, dte, lp, cfg).init(s0, system)
    acc = A.init(1, s0.shape[1], lp.capacity, cfg.K)
    chunk = EN.make_chunk(n, dte, lp, cfg, False)
    span = n // 40
    st1, acc1, _, _ = jax.block_until_ready(chunk(state, acc, system, span))
    walls = []
    for _ in range(3):
        t = time.perf_counter()
        out = jax.block_until_ready(chunk(st1, acc1, system, span))
        walls.append(time.perf_counter() - t)
    st2 = out[0]
    steps = int(st2.accepted[0] - st1.accepted[0] + st2.rejected[0] - st1.rejected[0])
    fev = int(st2.nfev[0] - st1.nfev[0])
    t_euler = B.euler_step_time(s0, system, lp, omega, 0.05, 20000)[0]
    w = min(walls)
    return dict(cap=cap, steps=steps, fev=fev, fev_per_step=fev / steps,
                us_per_step=w / steps * 1e6, us_per_fev=w / fev * 1e6,
                euler_us_per_step=t_euler * 1e6,
                overhead_us_per_step=(w / steps - fev / steps * t_euler) * 1e6)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--packing", default="ref")
    ap.add_argument("--caps", type=int, nargs="+", default=[200000, 50000, 20000])
    ap.add_argument("--one", type=int, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one is not None:
        import jax

        jax.config.update("jax_enable_x64", True)
        print(json.dumps(one(args.packing, args.one)), flush=True)
        return
    for cap in args.caps:  # one process per cap: the cap is read when the stepper is built
        subprocess.run([sys.executable, __file__, "--packing", args.packing, "--one",
                        str(cap)], check=True)


if __name__ == "__main__":
    main()
