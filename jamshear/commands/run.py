"""``jamshear run``: the oscillatory-shear protocol on a packing file."""

from __future__ import annotations

import argparse


def register(sub) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "run", help="run oscillatory shear on packings and write a run file",
        description="Drive every selected packing through CYCLES cycles of "
        "γ = γ0 sin ωt (overdamped Euler, SPEC §2/§4, or --dynamics underdamped), measuring G'_n, G''_n per cycle, "
        "the last cycle's Fourier coefficients, stroboscopic states and contact changes.",
    )
    p.add_argument("packings", help="packing file from `jamshear prepare`")
    p.add_argument("--gamma0", type=float, required=True, help="strain amplitude, 0 ≤ γ0 ≤ 0.5")
    p.add_argument("--omega", type=float, default=None,
                   help="angular frequency ω > 0 [1/τ0] (required unless --protocol aqs)")
    p.add_argument("--cycles", type=int, default=20, help="number of cycles n_c ≥ 1 (default 20)")
    p.add_argument("--out", required=True, help="output run file (HDF5)")
    p.add_argument("--dt", type=float, default=0.05,
                   help="requested time step [τ0] (default 0.05; below the Euler limit)")
    p.add_argument("--K", type=int, default=5, help="stress/trajectory harmonics 1..K (default 5)")
    p.add_argument("--samples", default=None, help="sample indices, e.g. '0,2,4-7' (default all)")
    p.add_argument("--record-phases", type=int, default=None,
                   help="trajectory samples per recorded cycle (default min(256, steps per cycle))")
    p.add_argument("--record-cycles", type=int, default=None,
                   help="last cycles whose trajectory is sampled (default min(2, cycles))")
    p.add_argument("--skin", type=float, default=0.3, help="pair-list skin [d0] (default 0.3)")
    p.add_argument("--chunk-steps", type=int, default=0,
                   help="steps per compiled chunk (default: automatic)")
    p.add_argument("--checkpoint", default=None,
                   help="checkpoint file (default: OUT + '.ckpt'; removed after success)")
    p.add_argument("--checkpoint-interval", type=float, default=300.0,
                   help="seconds between checkpoints (default 300; 0 = every chunk)")
    p.add_argument("--resume", action="store_true",
                   help="continue from the checkpoint (same packings and parameters)")
    p.add_argument("--dynamics", choices=("overdamped", "underdamped"), default="overdamped",
                   help="equations of motion: overdamped Euler (SPEC §2, default) or "
                   "underdamped SLLOD + normal dashpot, leapfrog (SPEC §9)")
    p.add_argument("--integrator", choices=("euler", "rkc"), default="euler",
                   help="overdamped time stepper: the paper's fixed-step Euler scheme "
                   "(default) or adaptive RKC2 to --atol (docs/integrators.md; dt then "
                   "sets only the phase grid of chunk ends and recorded phases)")
    p.add_argument("--atol", type=float, default=1e-8,
                   help="rkc: absolute tolerance on positions, 0 < atol < 1e-3 [d0] "
                   "(default 1e-8)")
    p.add_argument("--mass", type=float, default=1.0,
                   help="particle mass m > 0 (underdamped; default 1)")
    p.add_argument("--eta", type=float, default=None,
                   help="normal dashpot η ≥ 0 (underdamped; default sqrt(m k))")
    p.add_argument("--protocol", choices=("dynamics", "aqs"), default="dynamics",
                   help="'dynamics' (time integration, default) or 'aqs': athermal "
                   "quasi-static strain steps with energy minimisation (SPEC §11)")
    p.add_argument("--steps-per-cycle", type=int, default=200,
                   help="AQS strain steps per cycle M ≥ 8 (default 200)")
    p.add_argument("--ftol", type=float, default=1e-12,
                   help="AQS minimisation tolerance max|F| [k d0] (default 1e-12)")
    p.add_argument("--minimizer", choices=("fire", "lbfgs"), default="fire",
                   help="AQS minimiser (default fire: measured faster, docs/aqs.md)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    import os

    import numpy as np

    from jamshear import __version__
    from jamshear import run as R
    from jamshear.checks import check_range
    from jamshear.checks import ParameterError
    from jamshear.commands.common import (check_output_path, parse_samples,
                                          remove_stale_temporaries)
    from jamshear.io import load_checkpoint, packing_hash, read_packings

    check_range("checkpoint_interval", args.checkpoint_interval, 0.0, None)
    out = check_output_path(args.out, "--out")
    pk, pattrs = read_packings(args.packings)
    idx = parse_samples(args.samples, pk.n_samples)
    pk = pk.select(idx)
    if args.protocol == "aqs":
        return _run_aqs(args, out, pk, idx)
    if args.omega is None:
        raise ParameterError("--omega is required for --protocol dynamics (ω > 0)")
    cfg = R.make_config(
        args.gamma0, args.omega, samples=pk.n_samples, dt=args.dt, cycles=args.cycles,
        K=args.K, record_cycles=args.record_cycles, record_phases=args.record_phases,
        skin=args.skin, chunk_steps=args.chunk_steps, dynamics=args.dynamics,
        mass=args.mass, eta=args.eta, integrator=args.integrator, atol=args.atol,
    )
    ckpt = check_output_path(args.checkpoint or (str(out) + ".ckpt"), "--checkpoint")
    if ckpt.resolve() == out.resolve():
        raise ParameterError(f"--checkpoint={str(ckpt)!r} must differ from --out")
    resume = args.resume
    if resume and not ckpt.exists():
        print(f"no checkpoint at {ckpt}: starting from the beginning")
        resume = False
    if resume:  # refuse a foreign checkpoint before any compilation, naming both files
        _, cmeta = load_checkpoint(ckpt)
        if cmeta.get("packing_hash") != packing_hash(pk):
            raise ParameterError(
                f"--resume: checkpoint {str(ckpt)!r} was made from other packings than "
                f"{str(args.packings)!r} (samples {args.samples or 'all'}); packing hash "
                f"{str(cmeta.get('packing_hash'))[:12]}… ≠ {packing_hash(pk)[:12]}…")
    meta = {"packings": str(args.packings), "samples_selected": idx, "version": __version__}
    try:
        result = R.run(pk, cfg, checkpoint=ckpt, resume=resume,
                       checkpoint_interval=args.checkpoint_interval, progress=not args.quiet,
                       meta=meta)
    except ParameterError as e:
        if resume and str(e).startswith("resume:"):
            raise ParameterError(f"--resume from {str(ckpt)!r}: {e}") from None
        raise
    R.write_run(out, result)
    if ckpt.exists():
        os.unlink(ckpt)
    remove_stale_temporaries(ckpt)  # left only by a writer killed with SIGKILL
    remove_stale_temporaries(out)
    d = result["data"]
    print(f"{'sample':>6} {'phi':>7} {'gamma0':>9} {'G_storage':>11} {'G_loss':>11} "
          f"{'dr':>10} {'state':>9} {'N_cc':>5}")
    for b, i in enumerate(idx):
        st = "absorbing" if d["absorbing"][b] else "plastic"
        print(f"{i:>6} {d['phi'][b]:7.4f} {d['gamma0'][b]:9.3g} {d['G_storage'][b]:11.5g} "
              f"{d['G_loss'][b]:11.5g} {d['dr'][b, -1]:10.3g} {st:>9} {int(d['N_cc'][b]):>5}")
    print(f"mean G' = {np.mean(d['G_storage']):.6g}, G'' = {np.mean(d['G_loss']):.6g} "
          f"over {len(idx)} samples; wrote {args.out}")
    return 0


def _run_aqs(args, out, pk, idx) -> int:
    import numpy as np

    from jamshear import __version__
    from jamshear import run as R
    from jamshear.aqs import run_aqs

    meta = {"packings": str(args.packings), "samples_selected": idx, "version": __version__}
    result = run_aqs(pk, args.gamma0, args.cycles, steps_per_cycle=args.steps_per_cycle,
                     K=args.K, ftol=args.ftol, minimizer=args.minimizer, skin=args.skin,
                     record_cycles=args.record_cycles, progress=not args.quiet, meta=meta)
    R.write_run(out, result)
    d = result["data"]
    print(f"AQS, {args.steps_per_cycle} strain steps per cycle: mean G' = "
          f"{np.mean(d['G_storage']):.6g}, G'' = {np.mean(d['G_loss']):.6g}, absorbing "
          f"{np.mean(d['absorbing']):.2f} over {len(idx)} samples; wrote {args.out}")
    return 0
