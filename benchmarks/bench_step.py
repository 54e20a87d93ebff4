"""Particle-steps per second of jamshear's overdamped step, against a one-thread
compiled (numba) loop of the identical step run in the same process (issue 3, "Speed").

    python benchmarks/bench_step.py             # N = 256, 1000, 4000 × B = 1, 8, 32
    python benchmarks/bench_step.py --quick     # N = 256, 1000 × B = 1, 8
    python benchmarks/bench_step.py --n 1000 --b 1 8 32 --devices 2

What is timed: ``lax.fori_loop`` over ``steps`` calls of the one-sample
``overdamped(...).step`` over the batch (``jamshear.engine.batch_step``, a ``vmap`` with
the batch rules of ``jamshear.batching``; pair
-list check and rebuild, pair pass, Euler update, energy flow), σ and the dissipation
summed in the carry so nothing is dead code; float64; compile time (lower + compile)
reported apart; ``--reps`` repetitions, each ended by ``block_until_ready``, with the
variants and the reference *interleaved* (every repetition times each once), the best
repetition of each reported, and the ratio also as the median of the per-repetition
ratios (``paired``), which a slow spell of the shared machine moves least.
``shipped`` is the stepper as shipped (its pair pass is
``jamshear.energy.pair_pass_complex``); ``plain`` the same stepper with that
pass replaced by the plain one built on ``jamshear.energy`` (``overdamped.pair_pass``),
to show what the kernel buys (``--variant both``). The reference (``reference_step.py``)
advances sample 0 of the same batch from the same state with the same pair list;
``ratio`` is jamshear's time per sample-step over the reference's. The final Σσ of both is compared as a check that
they perform the same step.

Packings: random positions at φ = 0.87, relaxed with ``jamshear.packing.relax`` to
max|F| ≤ 1e-3 (seconds; the step cost does not depend on how well they are relaxed),
one per N, copied B times with a random periodic translation each. Strain
γ0 = 0.01 at ω = 1e-2, Δt = 0.05, skin 0.3: no rebuild happens in the timed steps. The
list capacity is the time loop's (``jamshear.engine.LIST_HEADROOM``: 1.05 × the count, in
multiples of 64; ``--capacity-factor 1.3`` gives the earlier head-room).

One device is pinned to one XLA thread (``--xla_cpu_multi_thread_eigen=false
intra_op_parallelism_threads=1``, unless XLA_FLAGS is already set): "one core". (With
XLA's default thread pool the same runs were 1.3–2.5× slower in wall time on the shared
2-core benchmark machine.)
``--devices 2`` re-runs the B > 1 rows in a child process with
``--xla_force_host_platform_device_count=2``, the batch split over the two devices with
``jax.shard_map`` (each device runs the stepper on its half; the rebuild decision is
per sample), and reports the per-sample step time against the one-thread loop.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import subprocess
import sys
import time

ONE_THREAD = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
# (the device count must come first: flags after intra_op_parallelism_threads are lost)
TWO_DEVICES = "--xla_force_host_platform_device_count=2 " + ONE_THREAD
if __name__ == "__main__" and "XLA_FLAGS" not in os.environ:
    os.environ["XLA_FLAGS"] = TWO_DEVICES if "--child" in sys.argv else ONE_THREAD

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

jax.config.update("jax_enable_x64", True)

from jamshear import energy as E  # noqa: E402
from jamshear import packing as PK  # noqa: E402
from jamshear import pairs as P  # noqa: E402
from jamshear import engine as EN  # noqa: E402
from jamshear.dynamics import overdamped as OD  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import reference_step as R  # noqa: E402

PHI, GAMMA0, OMEGA, DT, SKIN = 0.87, 0.01, 1e-2, 0.05, 0.3
# list head-room of the time loop (jamshear.engine.LIST_HEADROOM; ``--capacity-factor``)
CAPACITY = dict(EN.LIST_HEADROOM)
N_STEP = int(np.ceil(2 * np.pi / (OMEGA * DT)))
DT_EFF = 2 * np.pi / (OMEGA * N_STEP)


def packing(n: int, seed: int = 0):
    """One relaxed packing (real coordinates), its diameters and box side."""
    rng = np.random.default_rng(seed)
    d = PK.bidisperse_diameters(n)
    L = float(PK.box_side(d, PHI))
    r = PK.relax(rng.uniform(0, L, (1, n, 2)), d[None], np.array([L]), ftol=1e-3,
                 max_steps=50_000).positions[0]
    return r, d, L


def batch(r, d, L, b: int, seed: int = 1):
    rng = np.random.default_rng(seed)
    s = np.mod(r / L + rng.random((b, 1, 2)), 1.0)
    s[0] = r / L
    system = OD.System(jnp.full(b, L), jnp.asarray(np.broadcast_to(d, (b, len(d)))),
                       jnp.full(b, GAMMA0), jnp.ones(b), jnp.ones(b))
    return jnp.asarray(s), system


@contextlib.contextmanager
def stepper_with(variant: str):
    """The stepper as shipped, or (``"plain"``) with its pair pass swapped for the plain
    ``overdamped.pair_pass`` while tracing."""
    saved = E.pair_pass_complex

    def plain(s, pairs, L, gamma, k):
        force, sigma, contact = OD.pair_pass(s, pairs, L, gamma, k)
        dr, r, du, _, _ = E.pair_terms(s, pairs, L, gamma, k)
        pair_sigma = dr[..., 0] * dr[..., 1] * du / r / jnp.asarray(L)[..., None] ** 2
        return (jax.lax.complex(force[..., 0], force[..., 1]), sigma, contact, pair_sigma)

    if variant == "plain":
        E.pair_pass_complex = plain
    try:
        yield
    finally:
        E.pair_pass_complex = saved


def loop_fn(stepper, steps: int):
    """``(state, system) -> (state, (B, 2) Σσ and Σ dissipated)`` over ``steps`` steps of
    the batch (the one-sample step vmapped, as the engine's step order runs it:
    :func:`jamshear.engine.batch_step`)."""
    step = EN.batch_step(stepper)

    def loop(state, system):
        def body(_, c):
            st, acc = c
            st, aux, _ = step(st, system)
            return st, acc + jnp.stack([aux.sigma, aux.diag[:, 1]], -1)

        return jax.lax.fori_loop(0, steps, body, (state, jnp.zeros((state.s.shape[0], 2))))

    return loop


def sharded(loop, mesh, spec):
    """``loop`` on each device's share of the batch (``jax.shard_map`` over axis 0)."""
    scalar = jax.sharding.PartitionSpec()

    def specs(tree):
        return jax.tree_util.tree_map(lambda x: scalar if jnp.ndim(x) == 0 else spec, tree)

    def wrapped(state, system):
        return jax.shard_map(loop, mesh=mesh, in_specs=(specs(state), specs(system)),
                             out_specs=(specs(state), spec), check_vma=False)(state, system)

    return wrapped


def timed(fn, reps):
    jax.block_until_ready(fn())
    best = np.inf
    for _ in range(reps):
        t = time.perf_counter()
        jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - t)
    return best


def bench_row(r, d, L, b, steps, reps, variants, devices=1):
    """One (N, B) row. The variants and the reference are timed *interleaved* — each
    repetition runs every variant and then the reference, so a slow spell of the shared
    machine hits both sides of a ratio — and each side reports its best repetition;
    ``ratio_*_paired`` is the median over repetitions of the ratio within a repetition."""
    s, system = batch(r, d, L, b)
    r_cut = float(np.max(d))
    cap = P.suggest_capacity(P.count_candidates(s, system.L, 0.0, r_cut + SKIN,
                                                system.diameters, SKIN), **CAPACITY)
    lp = OD.ListParams(r_cut, SKIN, cap)
    out = {"N": len(d), "B": b, "steps": steps, "capacity": cap, "devices": devices}
    runners = {}
    for name in variants:
        with stepper_with(name):
            stepper = OD.overdamped(N_STEP, DT_EFF, lp)
            state = stepper.init(s, system)
            args = (state, system)
            loop = loop_fn(stepper, steps)
            if devices > 1:
                mesh = jax.make_mesh((devices,), ("b",))
                spec = jax.sharding.PartitionSpec("b")
                args = jax.device_put(args, jax.tree_util.tree_map(
                    lambda x: jax.sharding.NamedSharding(
                        mesh, spec if jnp.ndim(x) else jax.sharding.PartitionSpec()), args))
                loop = sharded(loop, mesh, spec)
            t0 = time.perf_counter()
            compiled = jax.jit(loop).lower(*args).compile()
        out[f"compile_{name}_s"] = time.perf_counter() - t0
        final, acc = jax.block_until_ready(compiled(*args))  # also the warm-up
        out[f"{name}_rebuilds"] = int(not np.array_equal(np.asarray(final.pairs.s_ref),
                                                         np.asarray(state.pairs.s_ref)))
        out[f"{name}_sigma_sum0"] = float(np.asarray(acc)[0, 0])
        runners[name] = lambda c=compiled, a=args: jax.block_until_ready(c(*a))
    state = jax.device_get(state)
    cnt = int(state.pairs.count[0])
    pi, pj = np.asarray(state.pairs.i[0, :cnt]), np.asarray(state.pairs.j[0, :cnt])
    dij = np.asarray(state.pairs.dij[0, :cnt])

    def fresh():
        return R.Reference(np.asarray(s[0]), d, L, GAMMA0, pi, pj, dij, n_step=N_STEP,
                           dt=DT_EFF, r_cut=r_cut, skin=SKIN)

    t0 = time.perf_counter()
    fresh().advance(1)
    out["compile_ref_s"] = time.perf_counter() - t0
    last = {}

    def run_ref():
        last["ref"] = fresh().advance(steps)

    times = {name: [] for name in [*variants, "ref"]}
    for _ in range(reps):
        for name, fn in [*runners.items(), ("ref", run_ref)]:
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    for name, ts in times.items():
        best = min(ts)
        out[f"{name}_us_per_step"] = best / steps * 1e6
        out[f"{name}_pps"] = (1 if name == "ref" else b) * len(d) * steps / best
    out["ref_sigma_sum0"] = float(last["ref"].out[0])
    out["ref_rebuilds"] = last["ref"].rebuilds
    for name in variants:
        out[f"ratio_{name}"] = out[f"{name}_us_per_step"] / b / out["ref_us_per_step"]
        out[f"ratio_{name}_paired"] = float(np.median(
            np.asarray(times[name]) / b / np.asarray(times["ref"])))
        out[f"sigma_reldiff_{name}"] = abs(out[f"{name}_sigma_sum0"] / out["ref_sigma_sum0"] - 1.0)
    return out


def steps_for(n, b, budget=4e6):
    return int(np.clip(budget / (n * b), 50, 2000))


def print_row(o, variants):
    cols = [f"N={o['N']:5d} B={o['B']:3d} dev={o['devices']}"]
    for v in variants:
        cols.append(f"{v}: {o[f'{v}_us_per_step']:9.1f} us/step {o[f'{v}_pps']:.3g} p-steps/s "
                    f"(compile {o[f'compile_{v}_s']:.1f} s) x{o[f'ratio_{v}']:.2f} "
                    f"(paired median x{o[f'ratio_{v}_paired']:.2f})")
    cols.append(f"ref: {o['ref_us_per_step']:7.1f} us/sample-step")
    cols.append("Σσ vs ref " + " ".join(f"{o[f'sigma_reldiff_{v}']:.1e}" for v in variants))
    print(" | ".join(cols), flush=True)


def main(argv=None):
    global SKIN
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="N = 256, 1000 and B = 1, 8 only")
    ap.add_argument("--n", type=int, nargs="+", default=None)
    ap.add_argument("--b", type=int, nargs="+", default=None)
    ap.add_argument("--variant", choices=["shipped", "plain", "both"], default="shipped",
                    help="the stepper as shipped, with the plain pair pass, or both")
    ap.add_argument("--devices", type=int, default=1, help="also run B > 1 on 2 host devices")
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--skin", type=float, default=SKIN, help="pair-list skin [d0]")
    ap.add_argument("--capacity-factor", type=float, default=None,
                    help="list capacity = factor x count (default: jamshear.engine's, 1.05)")
    ap.add_argument("--json", default=None, help="write all rows to this file")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    ns = a.n or ([256, 1000] if a.quick else [256, 1000, 4000])
    bs = a.b or ([1, 8] if a.quick else [1, 8, 32])
    SKIN = a.skin
    if a.capacity_factor is not None:
        CAPACITY["factor"] = a.capacity_factor
    variants = ["shipped", "plain"] if a.variant == "both" else [a.variant]
    ndev = 2 if a.child else 1
    print(f"jax {jax.__version__}, devices {len(jax.devices())}, XLA_FLAGS="
          f"{os.environ.get('XLA_FLAGS', '')!r}, cores {os.cpu_count()}", flush=True)
    rows = []
    for n in ns:
        t0 = time.perf_counter()
        r, d, L = packing(n)
        print(f"packing N={n}: {time.perf_counter() - t0:.1f} s", flush=True)
        for b in bs:
            if ndev > 1 and b % ndev:
                continue
            o = bench_row(r, d, L, b, steps_for(n, b), a.reps, variants, ndev)
            rows.append(o)
            print_row(o, variants)
    if a.devices > 1 and not a.child:
        child = [sys.executable, __file__, "--child", "--variant", a.variant, "--reps",
                 str(a.reps), "--skin", str(a.skin)] + (
                     ["--capacity-factor", str(a.capacity_factor)]
                     if a.capacity_factor is not None else []) + [
                     "--n", *map(str, ns), "--b", *[str(b) for b in bs if b > 1]]
        env = dict(os.environ, XLA_FLAGS=TWO_DEVICES)
        print("--- 2 host devices (batch split with shard_map):", flush=True)
        res = subprocess.run(child + (["--json", a.json + ".2dev"] if a.json else []), env=env)
        if res.returncode:
            raise SystemExit(res.returncode)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
