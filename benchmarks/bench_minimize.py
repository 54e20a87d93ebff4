"""FIRE (jax-md, as in jamshear.packing.relax) against optax L-BFGS (zoom line search).

Task: N = 256 packings relaxed at φ = 0.86 are compressed affinely by Δφ = 1e-3 (one
step of the preparation protocol) and relaxed again to max |F| ≤ 1e-12 k d0. Both
minimisers see the same energy (jamshear.energy over the same fixed pair list, real
coordinates at γ = 0) and run inside one jitted ``while_loop`` per sample (vmapped over
samples). Compile time is measured separately (``jit(...).lower(...).compile()``) and
the run is timed with ``block_until_ready``.

    python benchmarks/bench_minimize.py [--samples 4] [--n 256] [--max-steps 200000]
"""

from __future__ import annotations

import argparse
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import optax  # noqa: E402
from jax_md import space as jmd_space  # noqa: E402

from jamshear import energy as E  # noqa: E402
from jamshear import packing  # noqa: E402
from jamshear import pairs as P  # noqa: E402
from jamshear.minimize import fire_minimize  # noqa: E402

FTOL = 1e-12
SKIN = 0.3


def fire_relax(r, L, pl, max_steps):
    """jamshear's FIRE set-up (jamshear.minimize.fire_minimize, as jamshear.packing uses it)."""
    _, shift = jmd_space.periodic(L, wrapped=False)
    st, n = fire_minimize(lambda x, **_: E.forces(x / L, pl, L, 0.0), shift, r, FTOL,
                          max_steps)
    return st.position, jnp.max(jnp.abs(st.force)), n, n  # one force evaluation per step


def lbfgs_relax(r, L, pl, max_steps):
    """optax.lbfgs (memory 10, zoom line search) on U(r)."""
    fun = lambda x: E.energy(x / L, pl, L, 0.0)  # noqa: E731
    opt = optax.lbfgs()
    vg = optax.value_and_grad_from_state(fun)

    def fmax(g):
        return jnp.max(jnp.abs(g))

    def cond(c):
        x, state, n, _ = c
        g = optax.tree.get(state, "grad")
        return ((n == 0) | (fmax(g) > FTOL)) & (n < max_steps)

    def body(c):
        x, state, n, ev = c
        v, g = vg(x, state=state)
        upd, state = opt.update(g, state, x, value=v, grad=g, value_fn=fun)
        ev = ev + jnp.asarray(optax.tree.get(state, "num_linesearch_steps"), jnp.int32)
        return optax.apply_updates(x, upd), state, n + 1, ev

    zero = jnp.zeros((), jnp.int32)
    x, state, n, ev = jax.lax.while_loop(cond, body, (r, opt.init(r), zero, zero))
    return x, fmax(jax.grad(fun)(x)), n, ev + 1  # + the first evaluation


def bench(name, fn, r, L, pl, max_steps, repeat):
    f = jax.jit(jax.vmap(lambda a, b, c: fn(a, b, c, max_steps)))
    t0 = time.perf_counter()
    comp = f.lower(r, L, pl).compile()
    t_comp = time.perf_counter() - t0
    t_run = np.inf
    for _ in range(repeat):  # best of `repeat`: the CPU may be shared
        t0 = time.perf_counter()
        x, fm, n, ev = jax.block_until_ready(comp(r, L, pl))
        t_run = min(t_run, time.perf_counter() - t0)
    moved = np.asarray(P.needs_rebuild(pl, x / L[:, None, None], L, 0.0, 1.0, SKIN))
    assert not moved.any(), "pair list went stale: raise SKIN"
    e = np.asarray(E.energy(x / L[:, None, None], pl, L, 0.0))
    return dict(name=name, compile=t_comp, run=t_run, iters=np.asarray(n), evals=np.asarray(ev),
                fmax=np.asarray(fm), energy=e)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=256)
    ap.add_argument("--samples", type=int, default=4)
    ap.add_argument("--phi", type=float, default=0.86)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--max-steps", type=int, default=200_000, help="FIRE step cap")
    ap.add_argument("--max-iters", type=int, default=20_000, help="L-BFGS iteration cap")
    ap.add_argument("--repeat", type=int, default=5, help="timed runs, best is reported")
    a = ap.parse_args()
    print(f"jax {jax.__version__} on {jax.devices()[0].platform}; N={a.n}, S={a.samples}, "
          f"phi={a.phi} -> {a.phi + 1e-3}, ftol={FTOL:g}")
    t0 = time.perf_counter()
    pk, _, _ = packing.prepare(a.n, a.phi, a.samples, a.seed)
    print(f"prepared start packings in {time.perf_counter() - t0:.1f} s")
    d = jnp.asarray(pk.diameters)
    L = jnp.asarray(packing.box_side(pk.diameters, a.phi + 1e-3))
    r = jnp.asarray(pk.positions) * (L / jnp.asarray(pk.box_size))[:, None, None]
    s = r / L[:, None, None]
    r_list = float(d.max()) + SKIN
    cap = P.suggest_capacity(P.count_candidates(s, L, 0.0, r_list))
    pl = P.build(s, d, L, jnp.zeros_like(L), r_list, cap)
    f0 = np.asarray(jnp.max(jnp.abs(E.forces(s, pl, L, 0.0)), axis=(-1, -2)))
    print(f"after the compression step: max|F| = {f0.max():.2e}")
    rows = [bench("jax-md FIRE", fire_relax, r, L, pl, a.max_steps, a.repeat),
            bench("optax L-BFGS (zoom)", lbfgs_relax, r, L, pl, a.max_iters, a.repeat)]
    base = rows[0]["run"]
    print(f"\n{'minimiser':20s} {'compile/s':>9s} {'run/s':>6s} {'ratio':>5s} "
          f"{'iterations per sample':>24s} {'U/F evaluations':>24s} {'max|F|':>9s} conv.")
    for w in rows:
        ok = np.all(w["fmax"] <= FTOL)
        print(f"{w['name']:20s} {w['compile']:9.2f} {w['run']:6.2f} {w['run'] / base:5.2f} "
              f"{str(w['iters'].tolist()):>24s} {str(w['evals'].tolist()):>24s} "
              f"{w['fmax'].max():9.2e} {ok}")
    de = np.max(np.abs(rows[0]["energy"] - rows[1]["energy"]) / rows[0]["energy"])
    print(f"relative energy difference of the two minima: {de:.1e}")


if __name__ == "__main__":
    main()
