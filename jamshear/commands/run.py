"""``jamshear run``: the oscillatory-shear protocol on a packing file."""

from __future__ import annotations

import argparse


def register(sub) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "run", help="run oscillatory shear on packings and write a run file",
        description="Drive every selected packing through CYCLES cycles of "
        "γ = γ0 sin ωt (overdamped Euler, SPEC §2/§4), measuring G'_n, G''_n per cycle, "
        "the last cycle's Fourier coefficients, stroboscopic states and contact changes.",
    )
    p.add_argument("packings", help="packing file from `jamshear prepare`")
    p.add_argument("--gamma0", type=float, required=True, help="strain amplitude, 0 ≤ γ0 ≤ 0.5")
    p.add_argument("--omega", type=float, required=True, help="angular frequency ω > 0 [1/τ0]")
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
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    import os
    from pathlib import Path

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
    cfg = R.make_config(
        args.gamma0, args.omega, samples=pk.n_samples, dt=args.dt, cycles=args.cycles,
        K=args.K, record_cycles=args.record_cycles, record_phases=args.record_phases,
        skin=args.skin, chunk_steps=args.chunk_steps,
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
