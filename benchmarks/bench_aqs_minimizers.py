"""AQS strain steps: jax-md FIRE against optax L-BFGS (jamshear.aqs minimisers).

Task: one AQS cycle (M strain steps along γ0 sin θ, minimisation to max|F| ≤ ftol after
each) of the independent reference packing (tests/data/reference, N = 256, φ = 0.87),
starting from its minimum at γ = 0. Both minimisers run the same compiled cycle of
``jamshear.aqs`` (same energy, forces, pair list and rebuild logic); only the
minimiser differs. Compile time (``lower().compile()``) is separated from run time
(``block_until_ready``, best of ``--repeat``). Reports iterations per strain step
(FIRE: one force evaluation each; L-BFGS: ≥ 1 energy+gradient each, line search), run
time per step, G' and G'' of the cycle.

    python benchmarks/bench_aqs_minimizers.py [--gamma0 1e-4 1e-2] [--ftol 1e-10 1e-12]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from jamshear import aqs  # noqa: E402
from jamshear import pairs as P  # noqa: E402
from jamshear.analysis import moduli  # noqa: E402
from jamshear.dynamics.overdamped import ListParams  # noqa: E402

REF = Path(__file__).resolve().parents[1] / "tests" / "data" / "reference"


def one(minimizer, s0, diam, L, g0, M, ftol, repeat, skin=0.3):
    r_cut = float(diam.max())
    cap = P.suggest_capacity(P.count_candidates(s0, L, 0.0, r_cut + skin))
    cfg = aqs.AQSConfig(minimizer, ftol, 200_000, ListParams(r_cut, skin, cap))
    state, sigma0, _ = aqs._initial_jit(s0, diam, L, 1.0, cfg)
    gam = g0 * np.sin(2 * np.pi * np.arange(1, M + 1) / M)
    gam[-1] = 0.0
    gam = jnp.asarray(gam[:, None])
    t0 = time.perf_counter()
    comp = aqs._cycle_jit.lower(state, gam, L, diam, 1.0, cfg).compile()
    t_comp = time.perf_counter() - t0
    t_run = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        _, out = jax.block_until_ready(comp(state, gam, L, diam, 1.0))
        t_run = min(t_run, time.perf_counter() - t0)
    sig = np.concatenate([np.asarray(sigma0), np.asarray(out.sigma[:-1, 0])])
    gs, gl = moduli.harmonics(jnp.asarray(sig), g0, 1)
    it = np.asarray(out.iterations[:, 0])
    return dict(name=minimizer, compile=t_comp, run=t_run, it_mean=it.mean(), it_max=it.max(),
                fmax=float(np.max(out.max_force)), G=float(gs[0]), Gpp=float(gl[0]), M=M)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gamma0", type=float, nargs="+", default=[1e-4, 1e-2])
    ap.add_argument("--ftol", type=float, nargs="+", default=[1e-10, 1e-12])
    ap.add_argument("--steps", type=int, default=64, help="strain steps M per cycle")
    ap.add_argument("--repeat", type=int, default=2)
    a = ap.parse_args()
    d = np.load(REF / "packing_N256_phi087.npz")
    L = jnp.asarray([float(d["L"])])
    diam = jnp.asarray(d["diameters"][None])
    s0 = jnp.asarray(d["positions"][None] / float(d["L"]))
    print(f"jax {jax.__version__} on {jax.devices()[0].platform}; reference packing N=256, "
          f"M={a.steps} steps per cycle, one cycle")
    print(f"{'gamma0':>7} {'ftol':>6} {'minimiser':>9} {'compile/s':>9} {'run/s':>7} "
          f"{'ms/step':>8} {'ratio':>5} {'it/step':>8} {'max it':>7} {'max|F|':>8} "
          f"{'G_storage':>11} {'G_loss':>10}")
    for g0 in a.gamma0:
        for ftol in a.ftol:
            rows = [one(m, s0, diam, L, g0, a.steps, ftol, a.repeat) for m in aqs.MINIMIZERS]
            base = rows[0]["run"]
            for w in rows:
                print(f"{g0:7.0e} {ftol:6.0e} {w['name']:>9} {w['compile']:9.2f} "
                      f"{w['run']:7.2f} {1e3 * w['run'] / w['M']:8.1f} {w['run'] / base:5.2f} "
                      f"{w['it_mean']:8.1f} {w['it_max']:7d} {w['fmax']:8.1e} "
                      f"{w['G']:11.8f} {w['Gpp']:10.2e}", flush=True)


if __name__ == "__main__":
    main()
