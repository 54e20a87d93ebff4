"""Cost of pair-list rebuilds inside the time loop, against the previous implementation
run in the same process.

    python benchmarks/bench_rebuild.py                 # N = 256 and 1000, B = 8
    python benchmarks/bench_rebuild.py --n 1000 --b 16

Two measurements, one XLA thread (as ``bench_step.py``):

1. **One dense build** of the half list (``pairs.build``): the row-wise compaction now in
   ``pairs._row_major_nonzero`` against ``jnp.nonzero`` over the ``(N, N)`` candidate
   matrix (the previous code, kept here as the baseline). Both give the same list; the
   script checks it.
2. **One cycle of a plastic batch** (γ0 spread over 0.01–0.1 across the B samples, ω =
   1e-2, Δt = 0.05, fresh packings, so samples need rebuilds at different steps):
   the one-sample step as shipped, vmapped by the engine (``overdamped.rebuild_if_needed``:
   only the samples that fail the bound are rebuilt, ``batching.cond``: a ``lax.cond``
   per sample in a ``lax.map``) against the previous version (the
   whole batch rebuilt whenever one sample needs it, then selected per sample), with the
   same build. Σσ of the two runs must be identical (same lists, same trajectory).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

if __name__ == "__main__" and "XLA_FLAGS" not in os.environ:
    os.environ["XLA_FLAGS"] = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

jax.config.update("jax_enable_x64", True)

from jamshear import energy as E  # noqa: E402
from jamshear import engine as EN  # noqa: E402
from jamshear import pairs as P  # noqa: E402
from jamshear import protocol as PR  # noqa: E402
from jamshear.dynamics import overdamped as OD  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import bench_step as BS  # noqa: E402


def whole_batch_rebuild(pairs, s, system, gamma, lp, per_pair=()):
    """The previous ``maybe_rebuild``: every sample rebuilt when any needs it."""
    need = P.needs_rebuild(pairs, s, system.L, gamma, lp.r_cut, lp.skin)
    n = s.shape[-2]

    def select(new, old):
        return jnp.where(need.reshape(need.shape + (1,) * (new.ndim - need.ndim)), new, old)

    def rebuild(args):
        old, extra = args
        new = lp.build(s, system.diameters, system.L, gamma)  # the shipped list rule
        new = new._replace(overflow=new.overflow | old.overflow)
        extra_new = tuple(P.carry_over(old, new, v, n, fill=jnp.zeros((), v.dtype))
                          for v in extra)
        return (jax.tree.map(select, new, old),
                tuple(select(a, b) for a, b in zip(extra_new, extra)))

    any_need = jnp.any(need)
    pairs, per_pair = jax.lax.cond(any_need, rebuild, lambda a: a, (pairs, tuple(per_pair)))
    return pairs, per_pair, any_need


def build_row(n, reps):
    r, d, L = BS.packing(n)
    s = jnp.asarray(r / L)
    r_list = float(np.max(d)) + BS.SKIN
    cap = P.suggest_capacity(P.count_candidates(s[None], jnp.array([L]), 0.0, r_list,
                                                d[None], BS.SKIN))
    d = jnp.asarray(d)
    cand = jax.jit(lambda s: P._candidates_one(s, L, 0.0, r_list, d, BS.SKIN))
    rowwise = jax.jit(lambda s: P._row_major_nonzero(
        P._candidates_one(s, L, 0.0, r_list, d, BS.SKIN), cap))
    generic = jax.jit(lambda s: jnp.nonzero(P._candidates_one(s, L, 0.0, r_list, d, BS.SKIN),
                                            size=cap, fill_value=n - 1))
    same = all(np.array_equal(a, b) for a, b in zip(rowwise(s), generic(s)))
    t_c, t_r, t_g = (BS.timed(lambda f=f: f(s), reps) for f in (cand, rowwise, generic))
    print(f"build N={n:5d}: candidates {t_c * 1e3:6.2f} ms | row-wise list "
          f"{t_r * 1e3:6.2f} ms | jnp.nonzero list {t_g * 1e3:6.2f} ms | "
          f"x{t_g / t_r:.2f} | same list: {same}", flush=True)


def cycle_row(n, b):
    r, d, L = BS.packing(n)
    s, system = BS.batch(r, d, L, b)
    system = system._replace(gamma0=jnp.linspace(0.01, 0.1, b))
    r_cut = float(np.max(d))
    lp = OD.ListParams(r_cut, BS.SKIN, P.suggest_capacity(
        P.count_candidates(s, system.L, 0.0, r_cut + BS.SKIN, system.diameters, BS.SKIN),
        1.05, 64))
    st = OD.overdamped(BS.N_STEP, BS.DT_EFF, lp)
    state = st.init(s, system)
    shipped = EN.batch_step(st)  # the one-sample step vmapped: batching.cond per sample

    def per_sample(x):
        x, aux, _ = shipped(x, system)
        return x, jnp.any(aux.rebuilt), aux.sigma

    def whole_batch(x):  # the same Euler step with the previous whole-batch rebuild
        gamma = PR.strain(x.step, BS.N_STEP, system.gamma0)
        pairs, _, rebuilt = whole_batch_rebuild(x.pairs, x.s, system, gamma, lp)
        fz, sigma, _, _ = E.pair_pass_complex(x.s, pairs, system.L, gamma, system.k)
        v = E.fractional_velocity(jnp.stack([fz.real, fz.imag], -1), system.L, gamma,
                                  system.zeta)
        return x._replace(s=x.s + BS.DT_EFF * v, pairs=pairs, step=x.step + 1), rebuilt, sigma

    out = {}
    for name, step in (("per-sample", per_sample), ("whole-batch", whole_batch)):
        def loop(state, step=step):
            def body(_, c):
                x, k, sg = c
                x, rebuilt, sigma = step(x)
                return x, k + rebuilt, sg + sigma

            return jax.lax.fori_loop(0, BS.N_STEP, body, (state, 0, jnp.zeros(b)))

        f = jax.jit(loop).lower(state).compile()
        t = time.perf_counter()
        res = jax.block_until_ready(f(state))
        out[name] = (time.perf_counter() - t, int(res[1]), np.asarray(res[2]))
    (t1, k1, s1), (t2, _, s2) = out["per-sample"], out["whole-batch"]
    print(f"cycle N={n:5d} B={b:3d} ({BS.N_STEP} steps, {k1} steps with a rebuild): "
          f"per-sample {t1:6.1f} s | whole-batch {t2:6.1f} s | x{t2 / t1:.2f} | "
          f"identical Σσ: {bool(np.array_equal(s1, s2))}", flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, nargs="+", default=[256, 1000])
    ap.add_argument("--b", type=int, default=8)
    ap.add_argument("--reps", type=int, default=5)
    a = ap.parse_args(argv)
    print(f"jax {jax.__version__}, XLA_FLAGS={os.environ.get('XLA_FLAGS', '')!r}", flush=True)
    for n in a.n:
        build_row(n, a.reps)
    for n in a.n:
        cycle_row(n, a.b)


if __name__ == "__main__":
    main()
