"""Adaptive RKC2 against fixed-step Euler per cycle of oscillatory shear (issue 15).

Both integrators run through the engine's compiled chunk (``jamshear.oscillatory._make_chunk``)
on one sample of the reference packing (N = 256) or a prepared N = 1000 packing, in the
same process, interleaved (Euler, RKC, Euler), starting from rest:

* Euler: a fixed number of steps (``--euler-steps``, default 20 000) is timed and scaled
  to a cycle (``n_step = ceil(2π/(ω Δt))`` steps; 1.26e7 at ω = 1e-5); its force
  evaluations per cycle are ``n_step``.
* RKC: whole cycles for real (``--cycles``, default 2); wall time and force evaluations
  of the last cycle (``RKCState.nfev``: stages, ρ probes and list-rebuild evaluations).

Accuracy, G'_1 and G''_1 of the last cycle: at ω ≥ 1e-3 against the Δt → 0 limit of
Euler (Richardson, 2 E(Δt/2) − E(Δt), full cycles, both printed with Euler Δt = 0.05's
own error); at ω < 1e-3, where full Euler cycles are out of reach here, against RKC at
``atol = 1e-10`` (printed as "vs tight").

    python benchmarks/bench_integrators.py --omega 1e-2 1e-3 1e-4 1e-5 --gamma0 0.01
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)

from jamshear import accumulate as A  # noqa: E402
from jamshear import pairs as P  # noqa: E402
from jamshear import oscillatory as R  # noqa: E402
from jamshear.analysis import moduli as M  # noqa: E402
from jamshear.dynamics.overdamped import ListParams, System  # noqa: E402

REF = str(Path(__file__).resolve().parents[2] / "shared" / "reference"
          / "packing_N256_phi087.npz")


def setup(path, g0):
    d = np.load(path)
    L = float(d["L"])
    s0 = jnp.asarray(np.asarray(d["positions"]) / L)[None]
    system = System(jnp.array([L]), jnp.asarray(d["diameters"])[None], jnp.array([g0]),
                    jnp.ones(1), jnp.ones(1))
    r_cut = float(np.max(d["diameters"]))
    cap = P.suggest_capacity(P.count_candidates(s0, system.L, 0.0, r_cut + 0.3,
                                                system.diameters, 0.3),
                             **R.LIST_HEADROOM)
    return s0, system, ListParams(r_cut, 0.3, int(cap))


def cycles_of(integrator, s0, system, lp, omega, dt, cycles, atol=1e-8):
    """Run ``cycles`` full cycles through the engine chunk; returns per-cycle
    (G'_1, G''_1), last-cycle wall time and force evaluations."""
    cfg = R.make_config(float(system.gamma0[0]), omega, samples=1, dt=dt, cycles=cycles,
                        integrator=integrator, atol=atol)
    osc = R.oscillation(omega, dt, cycles)
    n, dte = osc.steps_per_cycle, osc.dt_eff
    state = R._factory(cfg)(n, dte, lp, cfg).init(s0, system)
    acc = A.init(1, s0.shape[1], lp.capacity, cfg.K)
    chunk = R._make_chunk(n, dte, lp, cfg, False)
    # compile (and warm) on a short target, then restart from rest
    jax.block_until_ready(chunk(state, acc, system, min(n, 64)))
    G, wall, nfev = [], 0.0, 0
    for _ in range(cycles):
        n0 = int(getattr(state, "nfev", jnp.zeros(1))[0])
        t = time.perf_counter()
        state, acc, finite, over = chunk(state, acc, system, n)
        jax.block_until_ready(state.s)
        wall = time.perf_counter() - t
        assert bool(finite) and not bool(over)
        nfev = (int(state.nfev[0]) - n0) if integrator == "rkc" else n
        g, gpp = M.harmonics_from_sums(acc.sum_sin, acc.sum_cos, system.gamma0, n)
        G.append((float(g[0, 0]), float(gpp[0, 0])))
        acc = A.reset_stress(acc)
    return np.array(G), wall, nfev, n


def euler_step_time(s0, system, lp, omega, dt, steps):
    cfg = R.make_config(float(system.gamma0[0]), omega, samples=1, dt=dt, cycles=1)
    osc = R.oscillation(omega, dt, 1)
    n, dte = osc.steps_per_cycle, osc.dt_eff
    state = R._factory(cfg)(n, dte, lp, cfg).init(s0, system)
    acc = A.init(1, s0.shape[1], lp.capacity, cfg.K)
    chunk = R._make_chunk(n, dte, lp, cfg, False)
    jax.block_until_ready(chunk(state, acc, system, 64))
    t = time.perf_counter()
    out = chunk(state, acc, system, steps)
    jax.block_until_ready(out[0].s)
    return (time.perf_counter() - t) / steps, n


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--packing", default=REF, help="npz with positions, diameters, L")
    ap.add_argument("--omega", type=float, nargs="+", default=[1e-2, 1e-3, 1e-4, 1e-5])
    ap.add_argument("--gamma0", type=float, nargs="+", default=[0.01])
    ap.add_argument("--cycles", type=int, default=2)
    ap.add_argument("--atol", type=float, default=1e-8)
    ap.add_argument("--euler-steps", type=int, default=20000)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    rows = []
    for g0 in args.gamma0:
        s0, system, lp = setup(args.packing, g0)
        for omega in args.omega:
            te1, n = euler_step_time(s0, system, lp, omega, 0.05, args.euler_steps)
            G, wall, nfev, _ = cycles_of("rkc", s0, system, lp, omega, 0.05, args.cycles,
                                         args.atol)
            te2, _ = euler_step_time(s0, system, lp, omega, 0.05, args.euler_steps)
            te = min(te1, te2)
            row = dict(N=int(s0.shape[1]), gamma0=g0, omega=omega, n_step=n,
                       euler_us_per_step=te * 1e6, euler_s_per_cycle=te * n,
                       rkc_s_per_cycle=wall, rkc_fev_per_cycle=nfev,
                       fev_ratio=n / nfev, wall_ratio=te * n / wall,
                       rkc_us_per_fev=wall / nfev * 1e6,
                       G_rkc=G[-1].tolist())
            if omega >= 1e-3:
                e1 = cycles_of("euler", s0, system, lp, omega, 0.05, args.cycles)[0][-1]
                e2 = cycles_of("euler", s0, system, lp, omega, 0.025, args.cycles)[0][-1]
                lim = 2 * e2 - e1
                row.update(ref="euler dt->0", err_rkc=np.abs(G[-1] - lim).tolist(),
                           err_euler=np.abs(e1 - lim).tolist())
            else:
                tight = cycles_of("rkc", s0, system, lp, omega, 0.05, args.cycles, 1e-10)[0]
                row.update(ref="rkc atol 1e-10", err_rkc=np.abs(G[-1] - tight[-1]).tolist())
            rows.append(row)
            print(json.dumps(row), flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
