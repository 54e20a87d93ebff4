"""Adaptive RKC2 against fixed-step Euler per cycle of oscillatory shear (issue 15).

Both integrators run through the engine's compiled chunk (``jamshear.oscillatory._make_chunk``)
on one sample, in the same process, interleaved (Euler, RKC, Euler), starting from rest.
Packings (``--packing``, several allowed): ``ref`` (the shared reference packing, N = 256,
φ = 0.87), ``prepare:N`` (``jamshear.packing.prepare(N, 0.87, seed=1)``, made at run time,
nothing cached), or a file the user passes (``.npz`` with positions, diameters, L, or a
``jamshear prepare`` packing file: its sample 0, or sample k as ``FILE.h5@k``), or the
state of a run at a cycle end, ``RUN.h5@i:c``: sample i of a ``jamshear run`` file at the
end of its cycle c (``strobe_positions``, where γ = 0), e.g. a state that has reached
its absorbing cycle (give that run's ω and the sample's γ0).

* Euler: ``--euler-steps`` steps (default 10 000, or one cycle if shorter) timed before
  and after the RKC cycle, the faster taken, and scaled to a cycle (``n_step =
  ceil(2π/(ω Δt))`` steps; 1.26e7 at ω = 1e-5); its force evaluations per cycle are
  ``n_step``.
* RKC (``--atol``, default 1e-8): ``--cycles`` whole cycles for real (default 1); wall
  time and force evaluations of the last cycle (``RKCState.nfev``: stages, ρ probes and
  list-rebuild evaluations), accepted/rejected steps and the most stages in a step;
  and of all cycles from rest (``*_all``: the issue's prototype counted 3 cycles).

Accuracy, |ΔG'_1| and |ΔG''_1| of the last cycle [k]: against the Δt → 0 limit of Euler
(Richardson, 2 E(Δt/2) − E(Δt) from Δt = 0.05 and 0.025, full cycles; Euler Δt = 0.05's
own error printed beside; ``--euler-cache DIR`` keeps those Euler cycles for reuse,
``*_max_cycles`` is the largest error over the cycles) where that is affordable — ω ≥ ``--richardson-min-omega``
(default 1e-3; 1e-4 at N = 256 costs 3.8e6 Euler steps per amplitude) — otherwise
against RKC at ``--tight-atol`` (default 1e-11; ``ref`` in the row says which). Compilation time of each chunk is
printed (``compile_s``; the chunks of one (packing, ω) are shared by its amplitudes).

    python benchmarks/bench_integrators.py --packing ref prepare:1000 \\
        --omega 1e-2 1e-3 1e-4 1e-5 --gamma0 0.01 0.08 --json rows.json

``--measure`` times the program of the measured cycle instead, for both integrators: the
last cycle of every run (the whole of a one-cycle run), which also adds the trajectory's
Fourier sums, the per-pair stress and the contact toggles at every step (Euler) or
accepted step (RKC). Their errors are the same (the steps do not change).

``--paired R`` times the last cycle R more times (rerun from its start), each right after
an Euler stretch of ``--euler-steps`` steps, and reports the median of the paired ratios
(``wall_ratio_paired``). Give the stretch about the RKC cycle's duration (e.g. 300 000
steps at N = 256, ω = 1e-5; 200 000 at N = 1000, ω = 1e-4): on this 2-core machine a
short stretch (10 000 steps, ~0.2 s) ran at 21–22 µs per step where a 9 s one averaged
29–32 µs (N = 256), so a short stretch against a long RKC cycle biases the ratio
against RKC by up to 1.5×.

``--stage-cost`` instead measures the cost of one RKC force evaluation at N = 1000
against a step of the one-thread numba loop of ``reference_step.py`` (issue 15 item 5),
interleaved; run it on one core with one XLA thread::

    XLA_FLAGS="--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1" \\
        taskset -c 0 python benchmarks/bench_integrators.py --stage-cost --packing prepare:1000
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)

from jamshear import accumulate as A  # noqa: E402
from jamshear import engine as EN  # noqa: E402
from jamshear import pairs as P  # noqa: E402
from jamshear import oscillatory as R  # noqa: E402
from jamshear.analysis import moduli as M  # noqa: E402
from jamshear.dynamics import rkc  # noqa: E402
from jamshear.dynamics.overdamped import ListParams, System  # noqa: E402

REF = str(Path(__file__).resolve().parents[2] / "shared" / "reference"
          / "packing_N256_phi087.npz")
SKIN = 0.3


def load_packing(spec: str):
    """``(positions (N, 2), diameters (N,), L)`` of one packing (module docstring)."""
    if spec == "ref":
        spec = REF if Path(REF).exists() else str(
            Path(__file__).resolve().parents[1] / "tests" / "data" / "reference"
            / "packing_N256_phi087.npz")
    if spec.startswith("prepare:"):
        from jamshear import packing

        n = int(spec.split(":")[1])
        t = time.perf_counter()
        pk, st, _ = packing.prepare(n, 0.87, 1, seed=1)
        print(f"# prepared N={n} phi=0.87 seed=1 in {time.perf_counter() - t:.0f} s "
              f"(z = {float(np.mean(st.z)):.3f})", flush=True)
        return pk.positions[0], pk.diameters[0], float(pk.box_size[0])
    if spec.endswith(".npz"):
        d = np.load(spec)
        return np.asarray(d["positions"]), np.asarray(d["diameters"]), float(d["L"])
    from jamshear.io import read_packings

    path, _, k = spec.partition("@")  # FILE.h5@k: sample k of a packing file (default 0)
    if ":" in k:  # RUN.h5@i:c: sample i of a run file at the end of its cycle c
        import h5py

        i, c = (int(x) for x in k.split(":"))
        with h5py.File(path, "r") as f:
            L = float(f["box_size"][i])
            r = np.mod(np.asarray(f["strobe_positions"][i, c]), L)  # γ = 0 at cycle ends
            return r, np.asarray(f["diameters"][i]), L
    k = int(k or 0)
    pk, _ = read_packings(path)
    return pk.positions[k], pk.diameters[k], float(pk.box_size[k])


def setup(packing, g0):
    r, d, L = packing
    s0 = jnp.asarray(r / L)[None]
    system = System(jnp.array([L]), jnp.asarray(d)[None], jnp.array([g0]), jnp.ones(1),
                    jnp.ones(1))
    r_cut = float(np.max(d))
    cap = P.suggest_capacity(P.count_candidates(s0, system.L, 0.0, r_cut + SKIN,
                                                system.diameters, SKIN),
                             **R.LIST_HEADROOM)
    return s0, system, ListParams(r_cut, SKIN, int(cap))


def add_cycle_args(ap, omega=1e-5, atol=2e-9):
    """``--packing``, ``--omega``, ``--gamma0``, ``--atol`` of the scripts that drive one
    sample through a cycle (bench_rkc_step_log.py, rkc_local_error.py)."""
    ap.add_argument("--packing", default="ref", help="packing spec (module docstring)")
    ap.add_argument("--omega", type=float, default=omega)
    ap.add_argument("--gamma0", type=float, default=0.01)
    ap.add_argument("--atol", type=float, default=atol)


_CHUNKS: dict = {}
MEASURE = False  # --measure: time the measured cycle's program (both integrators)


def chunk_for(cfg, n, dte, lp):
    """The engine's chunk, one per (integrator, schedule, list, atol) in this process;
    the first call's time (compilation) is kept in ``compile_s``."""
    key = (cfg.integrator, n, dte, lp, cfg.atol, MEASURE)
    if key not in _CHUNKS:
        _CHUNKS[key] = [R._make_chunk(n, dte, lp, cfg, MEASURE), None]
    return _CHUNKS[key]


def _warm(entry, state, acc, system, nsteps):
    t = time.perf_counter()
    jax.block_until_ready(entry[0](state, acc, system, nsteps))
    if entry[1] is None:
        entry[1] = time.perf_counter() - t


def cycles_of(integrator, s0, system, lp, omega, dt, cycles, atol=1e-8):
    """Run ``cycles`` full cycles through the engine chunk from rest; returns per-cycle
    (G'_1, G''_1) ``(cycles, 2)``, the last cycle's wall time and force evaluations,
    n_step and the RKC step statistics of the last cycle."""
    cfg = R.make_config(float(system.gamma0[0]), omega, samples=1, dt=dt, cycles=cycles,
                        integrator=integrator, atol=atol)
    osc = R.oscillation(omega, dt, cycles)
    n, dte = osc.steps_per_cycle, osc.dt_eff
    state = EN.chunk_stepper(n, dte, lp, cfg).init(s0, system)
    acc = A.init(1, s0.shape[1], lp.capacity, cfg.K)
    entry = chunk_for(cfg, n, dte, lp)
    _warm(entry, state, acc, system, min(n, 64))  # compile (and warm) on a short target
    G, wall, nfev, stats = [], 0.0, 0, {}
    walls, nfevs = [], []  # per cycle
    for _ in range(cycles):
        last_start = (state, acc)
        before = {f: int(getattr(state, f, jnp.zeros(1))[0])
                  for f in ("nfev", "accepted", "rejected")}
        t = time.perf_counter()
        state, acc, finite, over = entry[0](state, acc, system, n)
        jax.block_until_ready(state.s)
        wall = time.perf_counter() - t
        assert bool(finite) and not bool(over)
        if integrator == "rkc":
            stats = {f: int(getattr(state, f)[0]) - before[f] for f in before}
            stats["max_stages"] = int(state.max_stages[0])
            nfev = stats["nfev"]
        else:
            nfev = n
        walls.append(wall)
        nfevs.append(nfev)
        g, gpp = M.harmonics_from_sums(acc.sum_sin, acc.sum_cos, system.gamma0, n)
        G.append((float(g[0, 0]), float(gpp[0, 0])))
        acc = A.reset_stress(acc)
    stats["all_cycles"] = {"wall": sum(walls), "nfev": sum(nfevs), "walls": walls,
                           "nfevs": nfevs}
    # the last cycle again, from its start (paired timing against Euler: paired_ratio)
    stats["rerun_last"] = lambda: _timed(entry[0], *last_start, system, n)
    return np.array(G), wall, nfev, n, stats, entry[1]


def euler_cycles(s0, system, lp, omega, dt, cycles, spec, cache):
    """Per-cycle (G'_1, G''_1) ``(cycles, 2)`` of Euler at ``dt`` from rest, read from
    or written to ``cache`` (a folder, ``--euler-cache``) when given: the Δt → 0 limit
    at ω ≤ 1e-4 costs 10⁷–10⁸ Euler steps, and it does not change with the RKC code."""
    path = None
    if cache:
        path_, _, k = spec.partition("@")
        tag = (Path(path_).stem + (f"_s{k.replace(':', '_c')}" if k and k != "0" else "")
               if spec not in ("ref",) else "ref")
        name = f"euler_{tag}_g{float(system.gamma0[0]):g}_w{omega:g}_dt{dt:g}.json"
        path = Path(cache) / name
        if path.exists():
            d = json.loads(path.read_text())
            if len(d["G"]) >= cycles:
                return np.array(d["G"][:cycles]), d["wall_s"] * cycles / len(d["G"])
    G, wall, _, n, stats = cycles_of("euler", s0, system, lp, omega, dt, cycles)[:5]
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(dict(G=G.tolist(), wall_s=stats["all_cycles"]["wall"],
                                        n_step=n, packing=spec)))
    return G, stats["all_cycles"]["wall"]


def _timed(fn, state, acc, system, nsteps):
    t = time.perf_counter()
    jax.block_until_ready(fn(state, acc, system, nsteps)[0].s)
    return time.perf_counter() - t


def euler_stretch(s0, system, lp, omega, dt, steps):
    """``(time_it, n_step, compile_s)``: ``time_it()`` runs ``min(steps, n_step)`` Euler
    steps from rest through the engine chunk (compiled once) and returns seconds per
    step."""
    cfg = R.make_config(float(system.gamma0[0]), omega, samples=1, dt=dt, cycles=1,
                        integrator="euler")
    osc = R.oscillation(omega, dt, 1)
    n, dte = osc.steps_per_cycle, osc.dt_eff
    steps = min(steps, n)
    state = EN.chunk_stepper(n, dte, lp, cfg).init(s0, system)
    acc = A.init(1, s0.shape[1], lp.capacity, cfg.K)
    entry = chunk_for(cfg, n, dte, lp)
    _warm(entry, state, acc, system, 64)
    return (lambda: _timed(entry[0], state, acc, system, steps) / steps), n, entry[1]


def paired_ratio(rerun_last, euler_per_step, n_step, reps):
    """Less wall time per cycle, timed in pairs: each repetition times Euler's stretch
    and then RKC's last cycle (rerun from its start) back to back; returns the median of
    ``n_step · t_Euler / t_RKC`` over the pairs and the lists. On a shared machine the
    load moves both by up to 2× from one minute to the next; the ratio of two timings
    taken back to back is the one it disturbs least."""
    te, tr = [], []
    for _ in range(reps):
        te.append(euler_per_step())
        tr.append(rerun_last())
    ratios = [n_step * a / b for a, b in zip(te, tr)]
    return float(np.median(ratios)), dict(euler_us_per_step=[a * 1e6 for a in te],
                                          rkc_s=tr, ratios=ratios)


def euler_step_time(s0, system, lp, omega, dt, steps):
    """Seconds per Euler step over ``min(steps, n_step)`` steps from rest, n_step and
    the chunk's compilation time."""
    time_it, n, compile_s = euler_stretch(s0, system, lp, omega, dt, steps)
    return time_it(), n, compile_s


def richardson_affordable(omega, min_omega):
    return omega >= min_omega


def bench_row(packing, g0, omega, args, spec="ref"):
    s0, system, lp = setup(packing, g0)
    N = int(s0.shape[1])
    te1, n, ce = euler_step_time(s0, system, lp, omega, 0.05, args.euler_steps)
    G, wall, nfev, _, stats, cr = cycles_of("rkc", s0, system, lp, omega, 0.05, args.cycles,
                                            args.atol)
    te2, _, _ = euler_step_time(s0, system, lp, omega, 0.05, args.euler_steps)
    te = min(te1, te2)
    row = dict(N=N, gamma0=g0, omega=omega, n_step=n, measure=MEASURE,
               euler_us_per_step=te * 1e6,
               euler_s_per_cycle=te * n, rkc_s_per_cycle=wall, rkc_fev_per_cycle=nfev,
               rkc_accepted=stats["accepted"], rkc_rejected=stats["rejected"],
               rkc_max_stages=stats["max_stages"], fev_ratio=n / nfev,
               wall_ratio=te * n / wall, rkc_us_per_fev=wall / nfev * 1e6,
               compile_s={"euler": ce, "rkc": cr}, G_rkc=G[-1].tolist())
    # the protocol counts all cycles from rest (its prototype: 3 cycles)
    tot = stats["all_cycles"]
    row.update(cycles=args.cycles, G_rkc_cycles=G.tolist(), rkc_fev_all=tot["nfev"],
               rkc_s_cycles=tot["walls"], rkc_fev_cycles=tot["nfevs"],
               rkc_s_all=tot["wall"], fev_ratio_all=n * args.cycles / tot["nfev"],
               wall_ratio_all=te * n * args.cycles / tot["wall"])
    if richardson_affordable(omega, args.richardson_min_omega):
        e1, w1 = euler_cycles(s0, system, lp, omega, 0.05, args.cycles, spec,
                              args.euler_cache)
        e2 = euler_cycles(s0, system, lp, omega, 0.025, args.cycles, spec,
                          args.euler_cache)[0]
        lim_all = 2 * e2 - e1
        lim = lim_all[-1]
        row.update(ref="euler dt->0", err_rkc=np.abs(G[-1] - lim).tolist(),
                   err_euler=np.abs(e1[-1] - lim).tolist(),
                   euler_s_per_cycle_full=w1 / args.cycles,
                   err_rkc_max_cycles=np.max(np.abs(G - lim_all), 0).tolist(),
                   err_euler_max_cycles=np.max(np.abs(e1 - lim_all), 0).tolist())
    else:
        tight = cycles_of("rkc", s0, system, lp, omega, 0.05, args.cycles, args.tight_atol)
        lim = tight[0][-1]
        row.update(ref=f"rkc atol {args.tight_atol:g}",
                   err_rkc=np.abs(G[-1] - lim).tolist(), err_euler=None,
                   tight_fev_per_cycle=tight[2])
    row["G_ref"] = np.asarray(lim).tolist()
    if args.paired:
        ep = euler_stretch(s0, system, lp, omega, 0.05, args.euler_steps)[0]
        row["wall_ratio_paired"], row["paired"] = paired_ratio(stats["rerun_last"], ep, n,
                                                               args.paired)
    # the same cycle at other tolerances, against the same reference: the cost of accuracy
    row["extra_atol"] = []
    for atol in args.extra_atol:
        Ga, wall_a, nfev_a, _, st_a = cycles_of("rkc", s0, system, lp, omega, 0.05,
                                                args.cycles, atol)[:5]
        row["extra_atol"].append(dict(
            atol=atol, rkc_fev_per_cycle=nfev_a, rkc_s_per_cycle=wall_a, fev_ratio=n / nfev_a,
            wall_ratio=te * n / wall_a, err_rkc=np.abs(Ga[-1] - lim).tolist(),
            fev_ratio_all=n * args.cycles / st_a["all_cycles"]["nfev"],
            wall_ratio_all=te * n * args.cycles / st_a["all_cycles"]["wall"]))
        if args.paired:
            r, d = paired_ratio(st_a["rerun_last"], ep, n, args.paired)
            row["extra_atol"][-1].update(wall_ratio_paired=r, paired=d)
    return row


# ------------------------------------------------------------------ cost of one stage


def stage_cost(packing, args):
    """µs per RKC force evaluation (the real adaptive loop, ω = 1e-4, γ0 = 0.01, a
    stretch of ``n_step // 100`` grid steps after the first cycle's start), µs per
    bare stage (a ``fori_loop`` of the stage body: evaluation, skin test, contact
    toggles, Chebyshev update), and µs per step of the engine's Euler chunk and of the
    one-thread numba loop, timed interleaved (``--reps`` rounds, best of each)."""
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    import reference_step as RS

    omega, g0, dt = 1e-4, 0.01, 0.05
    s0, system, lp = setup(packing, g0)
    N = int(s0.shape[1])
    osc = R.oscillation(omega, dt, 1)
    n, dte = osc.steps_per_cycle, osc.dt_eff
    cfg = R.make_config(g0, omega, samples=1, dt=dt, cycles=1, integrator="rkc",
                        atol=args.atol)
    stp = rkc.stepper(n, dte, lp, cfg.atol)
    st = stp.init(s0, system)
    acc = A.init(1, N, lp.capacity, cfg.K)
    one = jax.tree.map(lambda a: a[0] if jnp.ndim(a) else a, (st, acc, system))
    span = n // 100
    adv = jax.jit(lambda s, a, y: stp.advance(s, a, y, span, False))
    out = jax.block_until_ready(adv(*one))
    fev = int(out[0].nfev) - int(one[0].nfev)
    stages = int(out[0].max_stages)

    # bare stages: the body of rkc's stage loop at s = `stages`, repeated
    tab = jnp.asarray(rkc.coefficient_table(rkc.S_MAX))
    sys1, pl = one[2], one[0].pairs
    ev0 = rkc.evaluate(one[0].s, pl, sys1, 0.0)
    h = float(out[0].h)
    co = tab[:, stages]
    nstage = 20 * stages

    @jax.jit
    def bare(y0, f0, contact):
        def stage(i, sc):
            ym1, ym2, prev, tog, bad = sc
            j = 2 + jnp.mod(i, stages - 1)
            cj = rkc.stage_scalars(co, j, h, sys1.gamma0 * 1e-3 * co[4, j - 1])
            g = cj[5]
            e = rkc.evaluate(ym1, pl, sys1, g)
            tog = tog + (e.contact != prev).astype(jnp.int32)
            bad = bad | P.needs_rebuild(pl, ym1, sys1.L, g, lp.r_cut, lp.skin)
            return rkc.stage_update(cj, y0, ym1, ym2, e.v, f0), ym1, e.contact, tog, bad

        y1 = y0 + co[2, 1] * h * f0
        return jax.lax.fori_loop(0, nstage, stage, (y1, y0, contact,
                                                    jnp.zeros(contact.shape, jnp.int32),
                                                    jnp.asarray(False)))

    jax.block_until_ready(bare(one[0].s, ev0.v, ev0.contact))

    # Euler engine chunk and numba loop (same packing, list and schedule)
    ecfg = cfg._replace(integrator="euler")
    est = R._factory(ecfg)(n, dte, lp, ecfg).init(s0, system)
    eacc = A.init(1, N, lp.capacity, cfg.K)
    echunk = R._make_chunk(n, dte, lp, ecfg, False)
    esteps = 4000
    jax.block_until_ready(echunk(est, eacc, system, esteps))
    pst = jax.device_get(est.pairs)
    cnt = int(pst.count[0])
    r, d, L = packing

    def numba_ref():
        return RS.Reference(r / L, d, L, g0, pst.i[0, :cnt], pst.j[0, :cnt],
                            pst.dij[0, :cnt], n_step=n, dt=dte, r_cut=lp.r_cut, skin=SKIN)

    numba_ref().advance(1)
    runs = {
        "rkc_loop_us_per_fev": (lambda: jax.block_until_ready(adv(*one)), fev),
        "rkc_bare_stage_us": (lambda: jax.block_until_ready(bare(one[0].s, ev0.v,
                                                                 ev0.contact)), nstage),
        "euler_engine_us_per_step": (lambda: jax.block_until_ready(
            echunk(est, eacc, system, esteps)), esteps),
        "numba_us_per_step": (lambda: numba_ref().advance(esteps), esteps),
    }
    times = {k: [] for k in runs}
    for _ in range(args.reps):
        for k, (fn, count) in runs.items():
            t = time.perf_counter()
            fn()
            times[k].append((time.perf_counter() - t) / count * 1e6)
    row = {k: min(v) for k, v in times.items()}
    ref = np.asarray(times["numba_us_per_step"])
    for k in ("rkc_loop_us_per_fev", "rkc_bare_stage_us", "euler_engine_us_per_step"):
        row[f"ratio_{k}"] = row[k] / row["numba_us_per_step"]
        row[f"ratio_{k}_paired_median"] = float(np.median(np.asarray(times[k]) / ref))
    row.update(N=N, capacity=lp.capacity, pairs=cnt, stages=stages, fev=fev,
               XLA_FLAGS=os.environ.get("XLA_FLAGS", ""), reps=args.reps)
    return row


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--packing", nargs="+", default=["ref"],
                    help="ref | prepare:N | FILE.npz | packings.h5 (sample 0)")
    ap.add_argument("--omega", type=float, nargs="+", default=[1e-2, 1e-3, 1e-4, 1e-5])
    ap.add_argument("--gamma0", type=float, nargs="+", default=[0.01, 0.08])
    ap.add_argument("--cycles", type=int, default=1)
    ap.add_argument("--atol", type=float, default=1e-8)
    ap.add_argument("--tight-atol", type=float, default=1e-11)
    ap.add_argument("--extra-atol", type=float, nargs="*", default=[],
                    help="also run RKC at these tolerances (same cycle, same reference)")
    ap.add_argument("--richardson-min-omega", type=float, default=1e-3)
    ap.add_argument("--euler-steps", type=int, default=10000)
    ap.add_argument("--euler-cache", default=None,
                    help="folder for the Euler cycles of the Δt → 0 limit (reused)")
    ap.add_argument("--stage-cost", action="store_true")
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--paired", type=int, default=0, metavar="R",
                    help="also time the last cycle R more times, each right after an Euler "
                         "stretch, and report the median paired ratio (wall_ratio_paired)")
    ap.add_argument("--measure", action="store_true",
                    help="time the measured cycle's program (module docstring)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    global MEASURE
    MEASURE = args.measure
    print(f"# load: {os.getloadavg()}", flush=True)
    rows = []
    for spec in args.packing:
        packing = load_packing(spec)
        if args.stage_cost:
            rows.append(stage_cost(packing, args))
            print(json.dumps(rows[-1]), flush=True)
            continue
        for omega in args.omega:
            for g0 in args.gamma0:
                row = bench_row(packing, g0, omega, args, spec)
                row["packing"] = spec
                row["load"] = os.getloadavg()[0]
                rows.append(row)
                print(json.dumps(row), flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
