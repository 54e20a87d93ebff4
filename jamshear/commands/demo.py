"""``jamshear demo``: the main job on a small default, end to end."""

from __future__ import annotations

import argparse


def register(sub) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "demo", help="prepare small packings, shear them and print the moduli",
        description="Prepare 4 packings of N=128 disks at φ=0.87, run 4 cycles of oscillatory "
        "shear at ω=1e-2 for γ0 = 1e-3 and 1e-2, and print G', G'' per γ0 with standard "
        "errors next to the exact linear response. Files go to --out (default ./jamshear-demo).",
    )
    p.add_argument("--out", default="jamshear-demo", help="output directory")
    p.add_argument("--n", type=int, default=128, help="disks per packing (default 128)")
    p.add_argument("--samples", type=int, default=4, help="packings (default 4)")
    p.add_argument("--cycles", type=int, default=4, help="cycles per run (default 4)")
    p.add_argument("--omega", type=float, default=1e-2, help="angular frequency (default 1e-2)")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    from pathlib import Path

    import numpy as np

    from jamshear import packing
    from jamshear import oscillatory as R
    from jamshear.analysis.moduli import ensemble_mean
    from jamshear.io import write_packings

    from jamshear.checks import check_n_particles, check_range

    check_n_particles(args.n)  # validate everything before any work or any file
    check_range("samples", args.samples, 1, None, integer=True)
    R.make_config(1e-2, args.omega, samples=1, cycles=args.cycles)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    print(f"preparing {args.samples} packings of N={args.n} at phi=0.87 ...", flush=True)
    pk, st, _ = packing.prepare(args.n, 0.87, args.samples, seed=1)
    write_packings(out / "packings.h5", pk, {"pressure": st.pressure, "z": st.z}, {"N": args.n})
    print(f"  z = {np.mean(st.z):.3f}, P = {np.mean(st.pressure):.4g}, "
          f"max|F| = {np.max(st.max_force):.1e}")
    gammas = [1e-3, 1e-2]
    S = pk.n_samples
    both = pk.select(np.r_[np.arange(S), np.arange(S)])
    g0 = np.repeat(gammas, S)
    cfg = R.make_config(g0, args.omega, samples=2 * S, cycles=args.cycles)
    print(f"running {args.cycles} cycles at omega={args.omega:g} for gamma0 = {gammas} "
          f"(one batch of {2 * S}) ...", flush=True)
    res = R.run(both, cfg, progress=True)
    R.write_run(out / "run.h5", res)
    d = res.data
    lin = _linear(pk, args.omega)
    print(f"\n{'gamma0':>8} {'G_storage':>18} {'G_loss':>18} {'absorbing':>10} {'N_cc':>6}")
    print(f"{'':>8} {'[k]':>18} {'[k]':>18} {'(fraction)':>10} {'(mean)':>6}")
    for g in gammas:
        sel = g0 == g
        gm, ge = ensemble_mean(d["G_storage"][sel])
        lm, le = ensemble_mean(d["G_loss"][sel])
        print(f"{g:8.0e} {float(gm):10.5f} ± {float(ge):.5f} {float(lm):10.5f} ± {float(le):.5f}"
              f" {np.mean(d['absorbing'][sel]):10.2f} {np.mean(d['N_cc'][sel]):6.1f}")
    if lin is not None:  # the exact small-amplitude limit the dynamics must approach
        print(f"{'linear':>8} {np.mean(lin[0]):10.5f}{'':10} {np.mean(lin[1]):10.5f}   "
              "(exact linear response, steady state)")
    print(f"\nG_storage, G_loss: storage and loss moduli G', G'' of the last cycle, mean ± "
          f"standard error over the {S} packings [k = spring constant]; absorbing: fraction "
          "of packings in an absorbing state (dr between the last cycle ends < 1e-4 d0); "
          "N_cc: contacts that changed back and forth over the last cycle, mean per packing.")
    print(f"\nfiles: {out / 'packings.h5'}, {out / 'run.h5'}")
    print("next:\n"
          f"  jamshear analyze {out / 'run.h5'}        # per-sample table: G'_n, G''_n, "
          "G'_T, states\n"
          f"  jamshear run {out / 'packings.h5'} --gamma0 1e-3 1e-2 3e-2 --omega "
          f"{args.omega:g} --cycles 20 --out {out / 'series.h5'}   # a γ0 series, "
          "thermo lines per cycle\n"
          f"  jamshear run ... --dump {out / 'traj.gsd'}   # GSD frames for OVITO/VMD\n"
          "  jamshear sweep examples/sweep-quick.toml --out sweep   # a φ × γ0 grid "
          "(README, docs/cluster.md)")
    return 0


def _linear(pk, omega):
    """Steady linear-response G', G'' per sample (dense Hessian, docs/model.md §10)."""
    from jamshear.analysis.linear import complex_modulus_batch

    gp, gpp = complex_modulus_batch(pk, [omega])
    return gp[:, 0], gpp[:, 0]
