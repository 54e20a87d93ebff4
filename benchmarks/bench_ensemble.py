"""Particle-steps per second of batched N = 1000 ensembles on whatever devices are present,
and the projected wall time of the paper-scale Fig. 2 sweep.

Runs the production chunk of ``jamshear.engine`` (overdamped step + stress harmonics, the
work of every cycle but the last) on B packings at φ = 0.87 (random positions relaxed with FIRE
to max|F| ≤ 1e-6: unrelaxed overlaps would move particles so fast that the pair list is
rebuilt every few steps, which no production run does), sharded over all local devices
exactly as ``jamshear run`` does. Compile time is reported apart. ``--order`` times the
chunk's two loop orders (``jamshear.engine.make_chunk(order=...)``: ``steps`` = the whole batch one
step at a time, ``samples`` = each sample through the whole chunk in turn, the CPU
default) in the same process.

    python benchmarks/bench_ensemble.py                    # default device(s)
    XLA_FLAGS=--xla_force_host_platform_device_count=2 python benchmarks/bench_ensemble.py
"""

from __future__ import annotations

import argparse
import json
import math
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from jamshear import accumulate as A  # noqa: E402
from jamshear import pairs as P  # noqa: E402
from jamshear import engine as EN  # noqa: E402
from jamshear import oscillatory as R  # noqa: E402
from jamshear.dynamics.overdamped import ListParams, System, overdamped  # noqa: E402
from jamshear.packing import bidisperse_diameters, box_side, relax  # noqa: E402

# Paper Fig. 2: 4 φ × γ0 grid at ω τ0 = 1e-4, n_c = 20, N = 1000.
PAPER_PHI = 4
PAPER_GAMMA0 = 12  # 1e-3 … 1e-1, log-spaced, as read off the figure
PAPER_STEPS = 20 * math.ceil(2 * math.pi / (1e-4 * 0.05))


def from_run(path, batch: int):
    """The first ``batch`` samples of a run file: final positions, diameters, L, γ0 — a
    production batch (mixed φ and γ0, absorbing and plastic samples alike)."""
    import h5py

    with h5py.File(path) as f:
        if batch > f["gamma0"].shape[0]:
            raise SystemExit(f"--from-run: {path} has {f['gamma0'].shape[0]} samples < {batch}")
        sel = slice(0, batch)
        L = f["box_size"][sel]
        return (f["final_positions"][sel] / L[:, None, None], f["diameters"][sel], L,
                f["gamma0"][sel])


def measure(n: int, batch: int, steps: int, mesh, order=None, run_file=None):
    if run_file is not None:
        s, diam, L, gamma0 = from_run(run_file, batch)
        n = s.shape[1]
    else:
        diam = np.broadcast_to(bidisperse_diameters(n), (batch, n)).copy()
        L = box_side(diam, np.full(batch, 0.87))
        s = np.asarray(jax.random.uniform(jax.random.PRNGKey(0), (1, n, 2), jnp.float64))
        r = relax(s * L[:1, None, None], diam[:1], L[:1], ftol=1e-6).positions
        s = np.repeat(r / L[:1, None, None], batch, axis=0)
        gamma0 = np.full(batch, 0.01)
    n_step = math.ceil(2 * math.pi / (1e-2 * 0.05))
    dt_eff = 2 * math.pi / (1e-2 * n_step)
    cap = P.suggest_capacity(P.count_candidates(s, L, 0.0, 1.3, diam, 0.3), **EN.LIST_HEADROOM)
    lp = ListParams(1.0, 0.3, cap)
    system = System(jnp.asarray(L), jnp.asarray(diam), jnp.asarray(gamma0),
                    jnp.ones(batch), jnp.ones(batch))
    cfg = R.make_config(0.01, 1e-2, samples=batch, cycles=20, integrator="euler")
    state = overdamped(n_step, dt_eff, lp).init(jnp.asarray(s), system)
    acc = A.init(batch, n, cap, cfg.K)
    chunk = EN.make_chunk(n_step, dt_eff, lp, cfg, False, mesh, order)
    t0 = time.perf_counter()
    out = chunk(state, acc, system, 2)
    jax.block_until_ready(out)
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    out = chunk(out[0], out[1], system, steps)
    jax.block_until_ready(out)
    run_s = time.perf_counter() - t0
    return compile_s, run_s / steps


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 8, 32])
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--samples", type=int, default=20, help="samples per (φ, γ0) in the projection")
    ap.add_argument("--order", nargs="+", default=[None], choices=[None, "steps", "samples"],
                    type=lambda x: None if x == "default" else x,
                    help="loop orders to time (default: the platform's default only)")
    ap.add_argument("--from-run", default=None, metavar="RUN.h5",
                    help="start from the final state of a run file's first B samples "
                    "(its φ, γ0 and N) instead of copies of one packing at γ0 = 0.01")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if args.from_run:
        import h5py

        with h5py.File(args.from_run) as f:
            args.n = f["diameters"].shape[1]
    mesh = EN.batch_mesh()
    devs = jax.local_devices()
    rows = []
    for b in args.batches:
        b_eff = b + (-b) % len(devs)
        for order in args.order:
            c, per_step = measure(args.n, b_eff, args.steps, mesh, order, args.from_run)
            rate = b_eff * args.n / per_step
            rows.append({"N": args.n, "B": b_eff, "order": order or "default",
                         "compile_s": c, "step_us": per_step * 1e6,
                         "per_sample_step_us": per_step * 1e6 / b_eff,
                         "particle_steps_per_s": rate})
    best = max(rows, key=lambda r: r["particle_steps_per_s"])
    total = PAPER_PHI * PAPER_GAMMA0 * args.samples * PAPER_STEPS * args.n
    proj_h = total / best["particle_steps_per_s"] / 3600
    report = {"devices": [str(d) for d in devs], "rows": rows,
              "paper_fig2": {"runs": PAPER_PHI * PAPER_GAMMA0 * args.samples,
                             "steps_per_run": PAPER_STEPS, "particle_steps": total,
                             "projected_hours_at_best_rate": proj_h}}
    if args.json:
        print(json.dumps(report, indent=2))
        return
    print(f"devices: {report['devices']}")
    print(f"{'N':>6} {'B':>5} {'order':>8} {'compile s':>10} {'µs/step':>10} {'µs/step/sample':>15} "
          f"{'particle-steps/s':>17}")
    for r in rows:
        print(f"{r['N']:>6} {r['B']:>5} {r['order']:>8} {r['compile_s']:>10.2f} {r['step_us']:>10.1f} "
              f"{r['per_sample_step_us']:>15.2f} {r['particle_steps_per_s']:>17.3e}")
    print(f"paper-scale Fig. 2 sweep ({report['paper_fig2']['runs']} runs × "
          f"{PAPER_STEPS:.3g} steps × N={args.n}): {proj_h:.1f} h at the best rate above")


if __name__ == "__main__":
    main()
