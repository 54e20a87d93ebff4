"""Interleaved wall time of RKC stepper options on one stretch of a cycle (issue 15;
benchmarks/README.md, "Session 13").

Each variant is a dict of keyword options of :func:`jamshear.dynamics.rkc.rkc` (e.g.
``{"stage_fit": false}``). All variants start from the same state (a first stretch of
a cycle from rest, ω = 1e-4, γ0 = 0.01, with the default options) and advance one sample
over the same span of time (``1/--frac`` of a cycle); the rounds are interleaved, so a
change of the machine's load falls on all variants alike, and each variant's time is
reported as the median of its ratio to the first variant's in the same round. The
variants cover the same time with their own steps: the ratio is the wall time per unit
of simulated time. What it leaves out: one chunk (no chunk ends inside the stretch), the
measured cycle's sums off (``measure=False``: their per-step work is not timed), and no
accuracy (compare the variants' errors with ``bench_integrators.py``). A variant that
faults or overflows its pair list is refused. Run on one core with one XLA thread::

    XLA_FLAGS="--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1" \\
        taskset -c 0 python benchmarks/bench_rkc_ab.py \\
        --packing results/medium/packings_N1000.h5 --atol 1e-9 \\
        '{"off": {"stage_fit": false}, "on": {}, "off2": {"stage_fit": false}}'
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("variants", help='JSON {"name": {rkc option: value}}')
    ap.add_argument("--packing", default="ref")
    ap.add_argument("--atol", type=float, default=1e-9)
    ap.add_argument("--frac", type=int, default=8, help="stretch = 1/FRAC of a cycle")
    ap.add_argument("--reps", type=int, default=9)
    args = ap.parse_args()
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    import jax
    import jax.numpy as jnp

    jax.config.update("jax_enable_x64", True)
    import bench_integrators as B
    from jamshear import accumulate as A
    from jamshear import oscillatory as R
    from jamshear.dynamics import rkc

    variants = json.loads(args.variants)
    omega, g0 = 1e-4, 0.01
    s0, system, lp = B.setup(B.load_packing(args.packing), g0)
    osc = R.oscillation(omega, 0.05, 1)
    n, dte = osc.steps_per_cycle, osc.dt_eff
    K = R.make_config(g0, omega, samples=1, dt=0.05, cycles=1, integrator="rkc",
                      atol=args.atol).K
    first = rkc.rkc(n, dte, lp, args.atol)
    st = first.init(s0, system)
    acc = A.init(1, s0.shape[1], lp.capacity, K)
    one = jax.tree.map(lambda a: a[0] if jnp.ndim(a) else a, (st, acc, system))
    lead = jax.jit(lambda s, a, y: first.advance(s, a, y, n // 4 + n // 7, False))
    o = jax.block_until_ready(lead(*one))
    start = (o[0], o[1], one[2])
    span = n // args.frac
    fns = {}
    for name, opts in variants.items():
        stp = rkc.rkc(n, dte, lp, args.atol, **opts)
        fn = jax.jit(lambda s, a, y, stp=stp: stp.advance(s, a, y, span, False))
        out = jax.block_until_ready(fn(*start))  # compile; counts of the stretch
        if bool(out[2]) or bool(out[0].pairs.overflow):
            raise SystemExit(f"variant {name}: the stretch faulted or overflowed")
        fns[name] = fn
        steps = int(out[0].accepted - start[0].accepted + out[0].rejected
                    - start[0].rejected)
        print(json.dumps(dict(variant=name, options=opts,
                              nfev=int(out[0].nfev - start[0].nfev), steps=steps)),
              flush=True)
    times = {k: [] for k in fns}
    for _ in range(args.reps):
        for k, fn in fns.items():
            t = time.perf_counter()
            jax.block_until_ready(fn(*start))
            times[k].append(time.perf_counter() - t)
    base = np.asarray(times[next(iter(times))])
    for k, ts in times.items():
        print(json.dumps(dict(variant=k, min_s=min(ts), median_s=float(np.median(ts)),
                              paired_ratio=float(np.median(np.asarray(ts) / base)),
                              reps=args.reps, load=os.getloadavg())), flush=True)


if __name__ == "__main__":
    main()
