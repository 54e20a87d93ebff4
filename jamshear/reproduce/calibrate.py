"""Short calibration runs for the cost model of ``jamshear reproduce`` (recipes.py
``CPU_COST``, ``RKC_EVALS_PER_CYCLE``)::

    python -m jamshear.reproduce.calibrate [--N 1000] [--omegas 1e-3,1e-4,1e-5]

One packing at φ = 0.87, one sample, γ0 = 0.01: one RKC cycle per ω (force evaluations
per cycle and wall seconds per evaluation, compilation excluded by a first short run),
one underdamped cycle at N = 256, ω = 1e-2 on 4 samples (seconds per sample-step) and
one AQS cycle of 16 strain steps (seconds per sample-step). Prints one JSON line per
measurement; run it on the machine (and load) the estimate is for, with
``JAMSHEAR_CPU_DEVICES=1`` for a one-core estimate.
"""

from __future__ import annotations

import argparse
import json
import time


def _timed(f):
    t0 = time.perf_counter()
    out = f()
    return out, time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--N", type=int, default=1000)
    ap.add_argument("--omegas", default="1e-3,1e-4,1e-5")
    ap.add_argument("--skip", default="", help="comma-separated: rkc, underdamped, aqs")
    a = ap.parse_args(argv)
    import numpy as np

    import jamshear

    jamshear.enable_x64()  # a script, not a library import
    from jamshear import oscillatory as R
    from jamshear import packing as PK

    skip = set(a.skip.split(","))
    (pk, _, _), t = _timed(lambda: PK.prepare(a.N, 0.87, 1, seed=1))
    print(json.dumps({"what": "prepare", "N": a.N, "seconds": t}), flush=True)
    if "rkc" not in skip:
        # compilation depends on the phase grid (hence on ω): estimate it as the first
        # minus the second run at ω = 0.05 and subtract it from each ω's time
        cfg = R.make_config(0.01, 0.05, samples=1, cycles=1, integrator="rkc", atol=1e-8,
                            record_phases=8)
        _, t_first = _timed(lambda: R.run(pk, cfg, progress=False))
        _, t_second = _timed(lambda: R.run(pk, cfg, progress=False))
        compile_s = max(t_first - t_second, 0.0)
        print(json.dumps({"what": "rkc_compile", "seconds": compile_s}), flush=True)
        for w in (float(x) for x in a.omegas.split(",")):
            cfg = R.make_config(0.01, w, samples=1, cycles=1, integrator="rkc", atol=1e-8,
                                record_phases=8)
            res, t = _timed(lambda: R.run(pk, cfg, progress=False))
            ev = float(np.sum(res.integrator_force_evaluations))
            t = max(t - compile_s, 1e-9)
            print(json.dumps({"what": "rkc", "N": a.N, "omega": w, "evals_per_cycle": ev,
                              "seconds": t, "seconds_per_eval": t / ev,
                              "G_loss": float(res.G_loss[0])}), flush=True)
    if "underdamped" not in skip:
        pu, _, _ = PK.prepare(256, 0.87, 4, seed=1)
        for cyc in (1, 2):  # the first includes compilation: the difference is one cycle
            cfg = R.make_config(0.01, 1e-2, samples=4, cycles=cyc, dynamics="underdamped",
                                record_phases=8)
            res, t = _timed(lambda: R.run(pu, cfg, progress=False))
            if cyc == 1:
                t1 = t
        from jamshear.protocol import steps_per_cycle

        steps = steps_per_cycle(1e-2, 0.05)
        print(json.dumps({"what": "underdamped", "N": 256, "samples": 4,
                          "seconds_per_cycle": t - t1,
                          "seconds_per_sample_step": (t - t1) / (4 * steps)}), flush=True)
    if "aqs" not in skip:
        from jamshear.aqs import run_aqs

        for cyc in (1, 2):
            _, t = _timed(lambda: run_aqs(pk, np.array([0.01]), cyc, steps_per_cycle=16))
            if cyc == 1:
                t1 = t
        print(json.dumps({"what": "aqs", "N": a.N, "seconds_per_sample_step": (t - t1) / 16}),
              flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
