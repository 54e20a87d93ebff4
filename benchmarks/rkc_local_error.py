"""RKC2's true local error and its estimate on a real state, against the step length
(issue 15; docs/integrators.md, "What sets the steps of an absorbing cycle").

A sample is driven from its packing to ``--t`` τ0 into the cycle (ω, γ0, atol as given).
From that state, single RKC2 steps of lengths ``h`` (a geometric set around the step the
controller proposes there) are taken with the stepper's own stage count and
coefficients (:func:`jamshear.dynamics.rkc.coefficients`, :func:`~jamshear.dynamics.rkc.evaluate`).
Each is compared with a reference over the same interval: ``m`` RKC2 substeps of
``h/m`` for m = M and 2M, extrapolated as (4 y_{2M} − y_M)/3. Printed per h: the RMS true
local error [d0], the embedded estimate the controller tests, their ratio, and the
local slopes d log(error)/d log(h). A slope near 3 is the non-stiff second-order
regime, where a higher order would buy longer steps; near 1–2 a stiff component or a
kink sets the error. Run::

    python benchmarks/rkc_local_error.py --packing RUN.h5@7:5 --omega 1e-5 \\
        --t 362050 --atol 2e-9
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np


def main():
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    import bench_integrators as B

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    B.add_cycle_args(ap)
    ap.add_argument("--t", type=float, nargs="+", default=[1000.0],
                    help="times into the cycle [τ0] at which to test")
    ap.add_argument("--factors", type=float, nargs="*",
                    default=[0.125, 0.25, 0.5, 1.0, 2.0, 4.0],
                    help="step lengths as multiples of the controller's proposal")
    ap.add_argument("--substeps", type=int, default=64, help="M of the reference")
    ap.add_argument("--json", help="append the rows to this JSON file")
    args = ap.parse_args()

    import jax
    import jax.numpy as jnp

    import jamshear

    jamshear.enable_x64()
    from jamshear import accumulate as A
    from jamshear import oscillatory as R
    from jamshear.dynamics import rkc
    from jamshear.protocol import strain

    s0, system, lp = B.setup(B.load_packing(args.packing), args.gamma0)
    osc = R.oscillation(args.omega, 0.05, 1)
    n, dte = osc.steps_per_cycle, osc.dt_eff
    stp = rkc.rkc(n, dte, lp, args.atol)
    st = stp.init(s0, system)
    acc = A.init(1, s0.shape[1], lp.capacity, 5)
    st1, acc1, sys1 = jax.tree.map(lambda a: a[0] if jnp.ndim(a) else a, (st, acc, system))
    adv = jax.jit(lambda s, a, y, k: stp.advance(s, a, y, k, False))
    L = float(sys1.L)

    def f(y, pairs, t):
        g = strain(t / dte, n, sys1.gamma0)
        return rkc.evaluate(y, pairs, sys1, g).v

    @jax.jit
    def cheb(y0, pairs, t0, h, co):
        """One RKC2 step with coefficients ``co (5, s + 1)``; the stage count is the
        table's length (static through the shape). Returns (y1, estimate vector)."""
        s = co.shape[1] - 1
        f0 = f(y0, pairs, t0)
        ym2, ym1 = y0, y0 + co[2, 1] * h * f0
        for j in range(2, s + 1):  # the stepper's own stage formula
            cj = rkc.stage_scalars(co, j, h, 0.0)
            y = rkc.stage_update(cj, y0, ym1, ym2, f(ym1, pairs, t0 + co[4, j - 1] * h), f0)
            ym2, ym1 = ym1, y
        fb = f(ym1, pairs, t0 + h)
        return ym1, L * (12.0 * (y0 - ym1) + 6.0 * h * (f0 + fb)) / 15.0

    def step(y0, pairs, t0, h, rho):
        s = int(rkc.stages_for(h, rho))
        return cheb(y0, pairs, t0, h, jnp.asarray(rkc.coefficients(s))), s

    def reference(y0, pairs, t0, h, rho, m):
        y = y0
        for k in range(m):
            y = step(y, pairs, t0 + k * h / m, h / m, rho)[0][0]
        return y

    rows = []
    t_done = 0.0
    for t_test in sorted(args.t):
        k = int(round((t_test - t_done) / dte))
        st1, acc1, fault = adv(st1, acc1, sys1, k)
        assert not bool(fault)
        t_done += k * dte
        y0, pairs, rho, h_prop = st1.s, st1.pairs, float(st1.rho), float(st1.h)
        out = []
        for fac in args.factors:
            h = fac * h_prop
            (y1, est), s = step(y0, pairs, t_done, h, rho)
            ya = reference(y0, pairs, t_done, h, rho, args.substeps)
            yb = reference(y0, pairs, t_done, h, rho, 2 * args.substeps)
            yref = (4.0 * yb - ya) / 3.0
            true = float(jnp.sqrt(jnp.mean((y1 - yref) ** 2))) * L
            ref_err = float(jnp.sqrt(jnp.mean((yb - ya) ** 2))) * L / 3.0
            e = float(jnp.sqrt(jnp.mean(est ** 2)))
            out.append(dict(h=h, stages=s, true_error=true, estimate=e,
                            estimate_over_true=e / true, reference_error=ref_err))
        for a, b in zip(out, out[1:]):
            lh = np.log(b["h"] / a["h"])
            b["slope_true"] = float(np.log(b["true_error"] / a["true_error"]) / lh)
            b["slope_estimate"] = float(np.log(b["estimate"] / a["estimate"]) / lh)
        row = dict(packing=args.packing, omega=args.omega, atol=args.atol, t=t_done,
                   h_proposed=h_prop, rho=rho, steps=out)
        rows.append(row)
        print(f"# t = {t_done:.1f} τ0: controller's next step {h_prop:.3g} τ0, ρ = {rho:.3g}")
        print("      h  stages   true err   estimate  est/true  slope(true)  slope(est)"
              "  ref err")
        for o in out:
            print(f"{o['h']:8.3g} {o['stages']:6d} {o['true_error']:10.3g} "
                  f"{o['estimate']:10.3g} {o['estimate_over_true']:8.2f} "
                  f"{o.get('slope_true', float('nan')):11.2f} "
                  f"{o.get('slope_estimate', float('nan')):11.2f} {o['reference_error']:8.2g}")
    if args.json:
        old = json.loads(open(args.json).read()) if os.path.exists(args.json) else []
        with open(args.json, "w") as fh:
            json.dump(old + rows, fh, indent=1)


if __name__ == "__main__":
    main()
