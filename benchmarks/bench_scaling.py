"""Cost of the pair-list build against N: cell search vs dense search, one CPU core.

    python benchmarks/bench_scaling.py                  # N = 1e3 .. 2.56e5
    python benchmarks/bench_scaling.py --quick          # N = 1e3, 4e3, 1.6e4
    python benchmarks/bench_scaling.py --n 1000 64000 --dense-max 4000 --jaxmd
    python benchmarks/bench_scaling.py --run-cycle 16   # 1 cycle of a 16x16-tiled packing

Per N, in a fresh subprocess (so that its peak RSS is its own), one XLA thread:

* a cheap random configuration (uniform positions, the bidisperse diameters of
  ``packing.bidisperse_diameters`` at φ = 0.87, ``packing.box_side``) — the build's cost
  depends on the density, not on force balance;
* ``build``: one ``pairs.build_fn`` with ``skin = 0.3`` (the time loops' rule), cell
  search (``method="cells"``) and, up to ``--dense-max``, the dense search, checked equal;
* ``force``: one force evaluation (``energy.pair_pass_complex``, what a time step costs);
* ``step``: one overdamped Euler step including the rebuild test (no rebuild);
* ``rss``: peak resident memory of the subprocess (``resource.getrusage``).

Medians over repetitions after a warm-up call (compile excluded); the fitted exponent is a
least-squares slope of log(build) against log(N). ``--jaxmd`` also times jax-md's
``partition.neighbor_list`` (OrderedSparse, fractional coordinates, box ``B(γ)``, one
cutoff ``r_list``) and checks its pair set against ours at the same single radius.

``--run-cycle K`` tiles the reference N = 256 packing (tests' ``reference_packing``; force
balanced, so its K x K tiling is too) to 256 K² disks and runs one cycle at ω = 0.1,
Δt = 0.05 (1257 steps) through ``jamshear.run``, reporting wall time and peak RSS.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time

if "XLA_FLAGS" not in os.environ:
    os.environ["XLA_FLAGS"] = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"

PHI = 0.87
SKIN = 0.3
REFERENCE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests", "data",
                         "reference", "packing_N256_phi087.npz")  # vendored, see its PROVENANCE.md


def _median_time(f, *args, reps=5, budget=20.0):
    import jax
    jax.block_until_ready(f(*args))
    ts = []
    t_end = time.perf_counter() + budget
    for _ in range(reps):
        t = time.perf_counter()
        jax.block_until_ready(f(*args))
        ts.append(time.perf_counter() - t)
        if time.perf_counter() > t_end:
            break
    return float(sorted(ts)[len(ts) // 2])


def worker(n: int, dense_max: int, jaxmd: bool, seed: int = 0) -> dict:
    import jax
    import jax.numpy as jnp
    import numpy as np
    jax.config.update("jax_enable_x64", True)
    from jamshear import pairs as P, packing
    from jamshear import energy as E
    from jamshear.dynamics import overdamped as OD

    d = np.asarray(packing.bidisperse_diameters(n))
    L = float(packing.box_side(d, PHI))
    s = jnp.asarray(np.random.default_rng(seed).random((n, 2)))
    dj = jnp.asarray(d)
    r_cut = float(d.max())
    r_list = r_cut + SKIN
    count = int(P.count_candidates(s, L, 0.0, r_list, dj, SKIN))
    cap = P.suggest_capacity(count, factor=1.05, quantum=64)
    out = {"n": n, "count": count, "capacity": cap}

    cells = jax.jit(lambda s: P.build_fn(s, dj, L, 0.0, r_list, cap, SKIN, method="cells"))
    pl = cells(s)
    assert int(pl.count) == count and not bool(pl.overflow)
    out["build_cells"] = _median_time(cells, s)
    if n <= dense_max:
        dense = jax.jit(lambda s: P.build_fn(s, dj, L, 0.0, r_list, cap, SKIN, method="dense"))
        ref = dense(s)
        out["same_as_dense"] = all(bool(jnp.array_equal(a, b)) for a, b in zip(pl, ref))
        out["build_dense"] = _median_time(dense, s, reps=3)
    force = jax.jit(lambda s, pl: E.pair_pass_complex(s, pl, L, 0.0, 1.0)[0])
    out["force"] = _median_time(force, s, pl, reps=20)

    lp = OD.ListParams(r_cut, SKIN, cap)
    system = OD.System(jnp.asarray(L), dj, jnp.asarray(0.1), jnp.asarray(1.0),
                       jnp.asarray(1.0))  # one sample: the stepper's own shapes
    stepper = OD.overdamped(1257, 0.05, lp)
    state = jax.jit(stepper.init)(s, system)
    step = jax.jit(lambda st: stepper.step(st, system)[0].s)
    out["step"] = _median_time(step, state, reps=20)

    if jaxmd:
        out.update(_jaxmd(s, dj, L, r_list, cap))
    out["rss_gb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
    return out


def _jaxmd(s, dj, L, r_list, cap):
    """jax-md's neighbour list in the sheared fractional box, at γ = 0.3 (one radius)."""
    import jax
    import jax.numpy as jnp
    import numpy as np
    from jax_md import partition, space as jspace
    from jamshear import pairs as P, space

    gamma = 0.3
    box = space.sheared_box(L, gamma)
    disp, _ = jspace.periodic_general(box, fractional_coordinates=True)
    w = s - jnp.floor(s)
    nl_fn = partition.neighbor_list(disp, box, r_list, dr_threshold=0.0,
                                    fractional_coordinates=True, capacity_multiplier=1.05,
                                    format=partition.OrderedSparse)
    t = time.perf_counter()
    nbrs = nl_fn.allocate(w)
    t_alloc = time.perf_counter() - t
    update = jax.jit(lambda w, nbrs: nl_fn.update(w, nbrs))
    t_upd = _median_time(update, w, nbrs)
    nbrs = update(w, nbrs)
    idx = np.asarray(nbrs.idx)
    n = s.shape[0]
    keep = idx[0] < n
    theirs = set(zip(np.minimum(idx[0][keep], idx[1][keep]).tolist(),
                     np.maximum(idx[0][keep], idx[1][keep]).tolist()))
    c1 = int(P.count_candidates(s, L, gamma, r_list, method="cells"))
    ours = P.build(s, dj, L, gamma, r_list, P.suggest_capacity(c1), method="cells")
    m = np.asarray(ours.mask)
    mine = set(zip(np.asarray(ours.i)[m].tolist(), np.asarray(ours.j)[m].tolist()))
    return {"jaxmd_alloc": t_alloc, "jaxmd_update": t_upd,
            "jaxmd_same": theirs == mine, "jaxmd_error": int(nbrs.error.code)}


def run_cycle(k: int) -> dict:
    import jax
    import numpy as np
    jax.config.update("jax_enable_x64", True)
    from jamshear import oscillatory as R
    from jamshear.io import Packings

    ref = np.load(REFERENCE)
    r0, d0, L0 = np.asarray(ref["positions"]), np.asarray(ref["diameters"]), float(ref["L"])
    shifts = np.array([(a, b) for b in range(k) for a in range(k)], np.float64) * L0
    r = (np.mod(r0, L0)[None, :, :] + shifts[:, None, :]).reshape(-1, 2)
    d = np.tile(d0, k * k)
    L = k * L0
    phi = np.pi / 4 * np.sum(d**2) / L**2
    pk = Packings(r[None], d[None], np.array([L]), np.array([phi]))
    cfg = R.make_config(0.05, 0.1, samples=1, dt=0.05, cycles=1, record_cycles=1)
    t = time.perf_counter()
    res = R.run(pk, cfg, progress=False)
    wall = time.perf_counter() - t
    return {"n": int(r.shape[0]), "wall_s": wall, "steps": 1257,
            "rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20,
            "keys": sorted(res.data)[:3]}


def _sub(args: list[str]) -> dict:
    out = subprocess.run([sys.executable, os.path.abspath(__file__)] + args,
                         capture_output=True, text=True)
    if out.returncode:
        sys.stderr.write(out.stderr[-3000:])
        raise SystemExit(f"worker {args} failed")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, nargs="+",
                    default=[1000, 4000, 16000, 64000, 256000])
    ap.add_argument("--quick", action="store_true", help="N = 1e3, 4e3, 1.6e4")
    ap.add_argument("--dense-max", type=int, default=4000,
                    help="largest N for the dense reference build (its memory is N²)")
    ap.add_argument("--jaxmd", action="store_true", help="also time jax-md's neighbor_list")
    ap.add_argument("--run-cycle", type=int, default=0, metavar="K",
                    help="one ω = 0.1 cycle of the reference packing tiled K x K")
    ap.add_argument("--worker", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--cycle-worker", type=int, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.worker:
        print(json.dumps(worker(a.worker, a.dense_max, a.jaxmd)))
        return
    if a.cycle_worker:
        print(json.dumps(run_cycle(a.cycle_worker)))
        return
    if a.run_cycle:
        r = _sub(["--cycle-worker", str(a.run_cycle)])
        print(f"1 cycle (ω = 0.1, 1257 steps) of N = {r['n']}: {r['wall_s']:.1f} s, "
              f"peak RSS {r['rss_gb']:.2f} GB")
        return
    ns = [1000, 4000, 16000] if a.quick else a.n
    rows = []
    extra = ["--dense-max", str(a.dense_max)] + (["--jaxmd"] if a.jaxmd else [])
    for n in ns:
        rows.append(_sub(["--worker", str(n)] + extra))
        r = rows[-1]
        print(f"# N={n} done", json.dumps(r), file=sys.stderr, flush=True)
    print(f"load average at the end: {os.getloadavg()[0]:.1f} (cores: {os.cpu_count()})")
    hdr = (f"{'N':>7} {'pairs':>8} {'cells ms':>9} {'dense ms':>9} {'force ms':>9} "
           f"{'step ms':>8} {'build/force':>11} {'RSS GB':>7}")
    if a.jaxmd:
        hdr += f" {'jax-md ms':>9} {'jax-md same':>11}"
    print(hdr)
    for r in rows:
        dense = f"{1e3 * r['build_dense']:9.1f}" if "build_dense" in r else f"{'-':>9}"
        line = (f"{r['n']:7d} {r['count']:8d} {1e3 * r['build_cells']:9.2f} {dense} "
                f"{1e3 * r['force']:9.3f} {1e3 * r['step']:8.3f} "
                f"{r['build_cells'] / r['force']:11.1f} {r['rss_gb']:7.2f}")
        if a.jaxmd:
            line += f" {1e3 * r['jaxmd_update']:9.2f} {str(r['jaxmd_same']):>11}"
        print(line)
        if r.get("same_as_dense") is False:
            print("  !! cell and dense lists differ")
    if len(rows) >= 2:
        import numpy as np
        x = np.log([r["n"] for r in rows])
        for key in ("build_cells", "force", "step"):
            slope = np.polyfit(x, np.log([r[key] for r in rows]), 1)[0]
            print(f"fitted exponent of {key}: {slope:.2f}")


if __name__ == "__main__":
    main()
