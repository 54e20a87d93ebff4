"""Where RKC's error in the third cycle's moduli comes from (issue 15; benchmarks/README.md,
"Session 15: the error budget").

Two questions about the G'_1, G''_1 error of RKC in the third cycle from rest (γ0 = 0.01),
against the Δt → 0 limit of the engine's Euler scheme (Richardson from Δt = 0.05 and
0.025, read from ``--euler-cache``, as ``bench_integrators.py`` writes it):

* **inherited or its own?** Cycles 1–2 run at one tolerance and cycle 3 at another
  (``--pairs A,B``): if the error came from the state reached after the first cycle's
  rearrangements, a tight A would shrink it at a fixed B.
* **where in the cycle?** (``--windows W --tight T``) The third cycle in W equal windows
  of phase, all at ``--base`` except one at T (each window in turn, and none): the change
  of the error when window k is tight is the part of the error made in window k (with the
  later windows' response to it). ``--split K``: window K again in 32 pieces, with 4 of
  them tight at a time, and the dissipation ∫|F|²/ζ dt of each piece (a plastic event is
  a spike in it).
* **quadrature or trajectory?** The same steps (the quadrature does not feed back into
  the trajectory, so the evaluation counts are equal), integrated once with the
  three-point rule of :func:`jamshear.dynamics.rkc.three_point` and once with the
  trapezoid (``three_point`` with ``have_prev`` false everywhere).

Each line is one run, ``err`` signed (RKC − limit) [k]. One core, one XLA thread::

    XLA_FLAGS="--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1" \\
        taskset -c 0 python benchmarks/bench_rkc_error_budget.py \\
        --packing results/medium/packings_N1000.h5@0 --euler-cache benchmarks/euler_cache \\
        --pairs 1e-8,1e-8 1e-10,1e-8 1e-9,1e-9 1e-10,1e-9 --quadrature 1e-8 1e-9 \
        --windows 8 --base 1e-8 --tight 1e-10
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--packing", default="ref")
    ap.add_argument("--omega", type=float, default=1e-4)
    ap.add_argument("--gamma0", type=float, default=0.01)
    ap.add_argument("--euler-cache", required=True)
    ap.add_argument("--pairs", nargs="*", default=[],
                    help="A,B: atol A for cycles 1-2, B for cycle 3")
    ap.add_argument("--quadrature", nargs="*", type=float, default=[],
                    help="atols at which the three-point rule and the trapezoid are compared")
    ap.add_argument("--windows", type=int, default=0, help="W windows of the third cycle")
    ap.add_argument("--base", type=float, default=1e-8)
    ap.add_argument("--tight", type=float, default=1e-10)
    ap.add_argument("--split", type=int, default=-1, help="window K in 32 pieces")
    ap.add_argument("--json", help="write the rows here")
    args = ap.parse_args()
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    import bench_integrators as B
    from jamshear.dynamics import rkc

    omega, g0, spec = args.omega, args.gamma0, args.packing
    s0, system, lp = B.setup(B.load_packing(spec), g0)
    e1 = B.euler_cycles(s0, system, lp, omega, 0.05, 3, spec, args.euler_cache)[0]
    e2 = B.euler_cycles(s0, system, lp, omega, 0.025, 3, spec, args.euler_cache)[0]
    lim = (2 * e2 - e1)[-1]
    rows = [dict(kind="euler dt=0.05", err=(e1[-1] - lim).tolist())]
    print(json.dumps(rows[-1]), flush=True)
    cyc = Cycles(args, s0, system, lp, lim)

    for pair in args.pairs:
        a, b = map(float, pair.split(","))
        state, acc, nfev = cyc.start(a)
        before = int(state.nfev[0])
        state, acc = cyc.advance(state, acc, b, cyc.n)
        rows.append(dict(kind="atol per cycle", atol_cycles_1_2=a, atol_cycle_3=b,
                         err=cyc.error(acc), nfev_cycles=nfev + [int(state.nfev[0]) - before]))
        print(json.dumps(rows[-1]), flush=True)

    if args.windows:
        rows += windows(args, cyc)

    three_point = rkc.three_point
    for name in ("three-point", "trapezoid"):
        if name == "trapezoid":  # read when the stepper is traced: a new stepper each
            rkc.three_point = lambda h, k, have_prev=True: three_point(h, k, False)
        for atol in args.quadrature:
            B._CHUNKS.clear()
            rkc.stepper.cache_clear()
            rkc.shared.cache_clear()  # the engine's stepper (schedule as data)
            G, _, nfev = B.cycles_of("rkc", s0, system, lp, omega, 0.05, 3, atol)[:3]
            rows.append(dict(kind="quadrature", rule=name, atol=atol, err=(G[-1] - lim).tolist(),
                             nfev_cycle_3=nfev))
            print(json.dumps(rows[-1]), flush=True)
    rkc.three_point = three_point
    if args.json:
        with open(args.json, "w") as f:
            json.dump(dict(packing=spec, omega=omega, gamma0=g0, rows=rows), f, indent=1)


class Cycles:
    """Cycles from rest through the engine's RKC chunks, one per atol (``chunk_for``)."""

    def __init__(self, args, s0, system, lp, lim):
        import bench_integrators as B
        from jamshear import oscillatory as R

        self.B, self.R, self.args = B, R, args
        self.s0, self.system, self.lp, self.lim = s0, system, lp, lim
        osc = R.oscillation(args.omega, 0.05, 3)
        self.n, self.dte = osc.steps_per_cycle, osc.dt_eff

    def config(self, atol):
        return self.R.make_config(self.args.gamma0, self.args.omega, samples=1, dt=0.05,
                                  cycles=3, integrator="rkc", atol=atol)

    def advance(self, state, acc, atol, nsteps):
        chunk = self.B.chunk_for(self.config(atol), self.n, self.dte, self.lp)[0]
        state, acc, finite, over = chunk(state, acc, self.system, nsteps)
        assert bool(finite) and not bool(over)
        return state, acc

    def start(self, atol):
        """The state after cycles 1-2 at ``atol``, with the stress sums reset, and the
        evaluations of each of the two cycles."""
        from jamshear import accumulate as A

        cfg = self.config(atol)
        state = self.R.EN.chunk_stepper(self.n, self.dte, self.lp, cfg).init(self.s0, self.system)
        acc = A.init(1, self.s0.shape[1], self.lp.capacity, cfg.K)
        nfev = []
        for _ in range(2):
            before = int(state.nfev[0])
            state, acc = self.advance(state, acc, atol, self.n)
            nfev.append(int(state.nfev[0]) - before)
            acc = A.reset_stress(acc)
        return state, acc, nfev

    def error(self, acc):
        """(G'_1, G''_1) of the cycle's sums less Euler's Δt → 0 limit [k]."""
        from jamshear.analysis import moduli as M

        g, gpp = M.harmonics_from_sums(acc.sum_sin, acc.sum_cos, self.system.gamma0, self.n)
        return (np.array([float(g[0, 0]), float(gpp[0, 0])]) - self.lim).tolist()


def windows(args, cyc):
    """The window rows (module docstring): cycles 1-2 at ``--base``, then the third cycle
    in pieces, some of them at ``--tight``."""
    W, n = args.windows, cyc.n
    start = cyc.start(args.base)[:2]
    edges = [round(n * k / W) for k in range(W + 1)]
    pieces = []  # (window, piece or -1, grid steps)
    for k in range(W):
        if k == args.split:
            b = np.linspace(edges[k], edges[k + 1], 33).round().astype(int)
            pieces += [(k, j, int(b[j + 1] - b[j])) for j in range(32)]
        else:
            pieces.append((k, -1, edges[k + 1] - edges[k]))

    def run(tight):  # tight: set of (window, piece)
        state, acc = start
        log = []
        for k, j, m in pieces:
            d0, f0 = float(acc.sum_diag[0, 1]), int(state.nfev[0])
            state, acc = cyc.advance(state, acc,
                                     args.tight if (k, j) in tight else args.base, m)
            log.append(dict(window=k, piece=j, diss=float(acc.sum_diag[0, 1]) - d0,
                            nfev=int(state.nfev[0]) - f0))
        return cyc.error(acc), log

    rows = []
    err, log = run(set())
    rows.append(dict(kind="windows", tight=None, err=err, nfev=sum(r["nfev"] for r in log),
                     pieces=log if args.split >= 0 else None))
    print(json.dumps({k: v for k, v in rows[-1].items() if k != "pieces"}), flush=True)
    K = args.split
    groups = [[(k, -1)] if k != K else [(K, j) for j in range(32)] for k in range(W)]
    if K >= 0:
        groups += [[(K, j) for j in range(g, g + 4)] for g in range(0, 32, 4)]
    for grp in groups:
        err, log = run(set(grp))
        rows.append(dict(kind="windows", tight=[list(x) for x in grp], err=err,
                         nfev=sum(r["nfev"] for r in log)))
        print(json.dumps(rows[-1]), flush=True)
    return rows


if __name__ == "__main__":
    main()
