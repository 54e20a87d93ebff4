"""What limits RKC's steps over one cycle: every step logged (issue 15; benchmarks/README.md,
"Session 23"; docs/integrators.md, "What sets the steps of an absorbing cycle").

One sample is driven through ``--cycles`` cycles from its packing (γ0, ω, atol as given;
the default options of :func:`jamshear.dynamics.rkc.rkc`) with a
:class:`~jamshear.dynamics.rkc.StepLog`, and the last cycle's steps are classified:

* ``cut``: ended just past a contact change predicted from the overlaps' secant;
* ``retry``: the first step after a rejection (its length set by the rejection);
* ``clipped``: shortened to end on a chunk's end;
* ``h_max``: at the cap T / MIN_STEPS_PER_CYCLE;
* ``error``: the rest, whose length the error controller chose;
* ``rejected``.

For each class: steps, force evaluations (stages) and their share, and the median step.
Then the cost per contact change (evaluations of the cycle over its toggles), the share
of evaluations within 10, 100 and 1000 τ0 after a toggle, and the steps, evaluations and
median step in ``--bins`` equal parts of the cycle. The host callback slows the run
(~2× at N = 1000) but leaves its numbers unchanged (tests/test_rkc.py). Run::

    python benchmarks/bench_rkc_step_log.py --packing RUN.h5@7:5 --omega 1e-5 \\
        --atol 2e-9 --json rows.json
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np


def classify(log: dict, h_max: float) -> dict:
    """Boolean masks ``{class: (n,)}`` of the steps of a :meth:`StepLog.table`."""
    acc = log["accepted"] > 0
    cut = acc & (log["cut"] > 0)
    retry = acc & ~cut & (log["retry"] > 0)
    clipped = acc & ~cut & ~retry & (log["clipped"] > 0)
    at_max = acc & ~cut & ~retry & ~clipped & (log["h"] >= h_max * (1 - 1e-9))
    error = acc & ~cut & ~retry & ~clipped & ~at_max
    return dict(cut=cut, retry=retry, clipped=clipped, h_max=at_max, error=error,
                rejected=~acc)


def summary(log: dict, period: float, h_max: float, bins: int) -> dict:
    """The tables of the module docstring for the steps of one cycle."""
    ev = log["stages"]
    total = float(ev.sum() + log["probe"].sum())
    classes = {}
    for name, m in classify(log, h_max).items():
        classes[name] = dict(steps=int(m.sum()), evaluations=int(ev[m].sum()),
                             share=round(float(ev[m].sum()) / total, 4),
                             median_h=float(np.median(log["h"][m])) if m.any() else None,
                             median_err=float(np.median(log["err"][m])) if m.any() else None)
    acc = log["accepted"] > 0
    t_end = log["t"] + log["h"]
    tog_t = t_end[acc & (log["toggles"] > 0)]  # accepted steps that toggled a contact
    n_tog = int(log["toggles"][acc].sum())
    # time since the last toggle before each step's start
    k = np.searchsorted(tog_t, log["t"], side="right") - 1
    since = np.where(k >= 0, log["t"] - tog_t[np.maximum(k, 0)], np.inf)
    near = {f"within_{w}": round(float(ev[since < w].sum()) / total, 4)
            for w in (10, 100, 1000)}
    t0 = log["t"][0]
    b = np.clip(((log["t"] - t0) / period * bins).astype(int), 0, bins - 1)
    per_bin = []
    for i in range(bins):
        m = b == i
        ma = m & acc
        per_bin.append(dict(phase=round(i / bins, 4), steps=int(m.sum()),
                            evaluations=int(ev[m].sum()),
                            toggles=int(log["toggles"][ma].sum()),
                            median_h=float(np.median(log["h"][ma])) if ma.any() else None))
    return dict(steps=int(len(ev)), accepted=int(acc.sum()), evaluations=int(total),
                probe_evaluations=int(log["probe"].sum()),
                rebuilds=int(log["rebuild"].sum()), toggles=n_tog,
                evaluations_per_toggle=round(total / max(n_tog, 1), 1),
                h_percentiles={str(q): float(np.percentile(log["h"][acc], q))
                               for q in (5, 25, 50, 75, 95)},
                classes=classes, near_toggle=near, bins=per_bin)


def main():
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    import bench_integrators as B

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    B.add_cycle_args(ap)
    ap.add_argument("--cycles", type=int, default=1, help="cycles from the packing; "
                    "the last one is logged")
    ap.add_argument("--bins", type=int, default=20)
    ap.add_argument("--json", help="append the row to this JSON file")
    args = ap.parse_args()

    import jax
    import jax.numpy as jnp

    import jamshear

    jamshear.enable_x64()
    from jamshear import accumulate as A
    from jamshear import oscillatory as R
    from jamshear.analysis import moduli as M
    from jamshear.dynamics import rkc

    s0, system, lp = B.setup(B.load_packing(args.packing), args.gamma0)
    osc = R.oscillation(args.omega, 0.05, args.cycles)
    n, dte = osc.steps_per_cycle, osc.dt_eff
    log = rkc.StepLog()
    stp = rkc.rkc(n, dte, lp, args.atol, log=log)
    quiet = rkc.rkc(n, dte, lp, args.atol)  # the cycles before the logged one
    cfg = R.make_config(args.gamma0, args.omega, samples=1, dt=0.05, cycles=args.cycles,
                        integrator="rkc", atol=args.atol)
    st = stp.init(s0, system)
    acc = A.init(1, s0.shape[1], lp.capacity, cfg.K)
    one = jax.tree.map(lambda a: a[0] if jnp.ndim(a) else a, (st, acc, system))
    st1, acc1, sys1 = one
    runs = {k: jax.jit(lambda s, a, y, adv=x.advance: adv(s, a, y, n, True))
            for k, x in (("quiet", quiet), ("logged", stp))}
    for c in range(args.cycles):
        before = (int(st1.nfev), int(st1.accepted), int(st1.rejected))
        acc1 = A.reset_stress(acc1)
        t = time.perf_counter()
        st1, acc1, fault = jax.block_until_ready(
            runs["logged" if c == args.cycles - 1 else "quiet"](st1, acc1, sys1))
        wall = time.perf_counter() - t
        assert not bool(fault), "the run faulted"
    g, gpp = M.harmonics_from_sums(acc1.sum_sin[None], acc1.sum_cos[None],
                                   system.gamma0, n)
    tab = log.table()
    period = n * dte
    row = dict(packing=args.packing, N=int(s0.shape[1]), omega=args.omega,
               gamma0=args.gamma0, atol=args.atol, cycle=args.cycles,
               wall_s_with_log=round(wall, 1), G1=[float(g[0, 0]), float(gpp[0, 0])],
               # the stepper's own counters over the logged cycle (the log must agree)
               counters=dict(nfev=int(st1.nfev) - before[0],
                             accepted=int(st1.accepted) - before[1],
                             rejected=int(st1.rejected) - before[2]),
               **summary(tab, period, period / rkc.MIN_STEPS_PER_CYCLE, args.bins))
    print(json.dumps({k: v for k, v in row.items() if k != "bins"}, indent=1))
    print("phase  steps  evaluations  toggles  median h")
    for b in row["bins"]:
        print(f"{b['phase']:5.3f} {b['steps']:6d} {b['evaluations']:11d} {b['toggles']:8d}"
              f"  {b['median_h'] or float('nan'):8.3g}")
    if args.json:
        rows = json.loads(open(args.json).read()) if os.path.exists(args.json) else []
        rows.append(row)
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
