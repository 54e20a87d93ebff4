"""``jamshear run``: the oscillatory-shear protocol on a packing file."""

from __future__ import annotations

import argparse


def register(sub) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "run", help="run oscillatory shear on packings and write a run file",
        description="Drive every selected packing through CYCLES cycles of "
        "γ = γ0 sin ωt (overdamped: adaptive RKC2, or --integrator euler, docs/model.md "
        "§2/§4; or --dynamics underdamped), measuring G'_n, G''_n per cycle, "
        "the last cycle's Fourier coefficients, stroboscopic states and contact changes.",
    )
    p.add_argument("packings", help="packing file from `jamshear prepare`")
    p.add_argument("--gamma0", type=float, nargs="+", required=True, metavar="G",
                   help="strain amplitude(s), 0 ≤ γ0 ≤ 0.5; several values are crossed with "
                   "the packings: S packings × G amplitudes = S·G samples in one batch "
                   "(sample b = g·S + s: amplitude g, packing s)")
    p.add_argument("--omega", type=float, default=None,
                   help="angular frequency ω > 0 [1/τ0] (required unless --protocol aqs)")
    p.add_argument("--cycles", type=int, default=20, help="number of cycles n_c ≥ 1 (default 20)")
    p.add_argument("--out", required=True,
                   help="output run file (HDF5); locked while the run writes it (OUT.lock)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace an existing --out (and --dump files); refused otherwise")
    p.add_argument("--dt", type=float, default=0.05,
                   help="requested time step [τ0] (default 0.05; below the Euler limit): "
                   "the Euler step, or (rkc) the phase grid of chunk ends")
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
                   help="equations of motion: overdamped (docs/model.md §2, default) or "
                   "underdamped SLLOD + normal dashpot, leapfrog (docs/model.md §9)")
    p.add_argument("--integrator", choices=("rkc", "euler"), default=None,
                   help="overdamped time stepper: adaptive RKC2 to --atol (default; dt then "
                   "sets only the phase grid of chunk ends and recorded phases) or the "
                   "paper's fixed-step Euler scheme, error O(dt) (docs/integrators.md)")
    p.add_argument("--atol", type=float, default=1e-8,
                   help="rkc: absolute tolerance on positions, 0 < atol < 1e-3 [d0] "
                   "(default 1e-8)")
    p.add_argument("--mass", type=float, default=1.0,
                   help="particle mass m > 0 (underdamped; default 1)")
    p.add_argument("--eta", type=float, default=None,
                   help="normal dashpot η ≥ 0 (underdamped; default sqrt(m k))")
    p.add_argument("--protocol", choices=("dynamics", "aqs"), default="dynamics",
                   help="'dynamics' (time integration, default) or 'aqs': athermal "
                   "quasi-static strain steps with energy minimisation (docs/model.md §11)")
    p.add_argument("--steps-per-cycle", type=int, default=200,
                   help="AQS strain steps per cycle M ≥ 8 (default 200)")
    p.add_argument("--ftol", type=float, default=1e-12,
                   help="AQS minimisation tolerance max|F| [k d0] (default 1e-12)")
    p.add_argument("--minimizer", choices=("fire", "lbfgs"), default="fire",
                   help="AQS minimiser (default fire: measured faster, docs/aqs.md)")
    p.add_argument("--dump", default=None, metavar="FILE.gsd",
                   help="write GSD frames (OVITO/VMD) during the run, one file per sample: "
                   "FILE.s0000.gsd, FILE.s0001.gsd, ... (needs the gsd package); kept "
                   "consistent across --resume")
    p.add_argument("--dump-every", type=int, default=1, metavar="N",
                   help="a frame every N cycles or phases (default 1)")
    p.add_argument("--dump-unit", choices=("cycles", "phases"), default="cycles",
                   help="cycles: frames at cycle ends (γ = 0) and the start; phases: on the "
                   "grid of --record-phases points per cycle (default cycles)")
    p.add_argument("--log-every", type=int, default=1, metavar="N",
                   help="print a log line every N cycles: cycle, G', G'' (mean over samples), "
                   "dr, contacts (default 1; 0 = none)")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no log lines")
    p.set_defaults(func=run)
    return p


LEGEND = ("G', G'': storage and loss moduli of the last cycle [k] (k = spring constant, "
          "d0 = large-disk diameter); dr: mean displacement between the last cycle ends "
          "(min over periods m) [d0]; state: absorbing if dr < d_c, else plastic; N_cc: "
          "contacts that changed back and forth over the last cycle")


class _Log:
    """A run hook printing a LAMMPS-thermo-style line after every ``every`` cycles."""

    HEADER = (f"{'cycle':>6} {'G_storage':>11} {'G_loss':>11} {'dr':>10} {'contacts':>9}"
              f" {'wall_s':>8}   (mean over samples; G', G'' of the cycle [k], dr since "
              "the previous cycle end [d0]; wall_s: seconds since it, the first cycle's "
              "with the compilation)")

    def __init__(self, every: int, cycles: int):
        self.every, self.cycles, self.started = every, cycles, False

    def cycle_end(self, cycle, info):
        import numpy as np
        from tqdm import tqdm

        if cycle % self.every and cycle != self.cycles:
            return
        if not self.started:
            tqdm.write(self.HEADER)
            self.started = True
        tqdm.write(f"{cycle:>6} {np.mean(info['G_storage']):11.5g} "
                   f"{np.mean(info['G_loss']):11.5g} {np.mean(info['dr']):10.3e} "
                   f"{np.mean(info['contacts']):9.1f} {info.get('wall_s', np.nan):8.2f}")


class _Hooks:
    """Several run hooks as one (jamshear.run ``hook=``)."""

    def __init__(self, *hooks):
        self.hooks = [h for h in hooks if h is not None]
        self.framers = [h for h in self.hooks if hasattr(h, "frame")]

    def frame_offsets(self, cycle):
        return set().union(*(h.frame_offsets(cycle) for h in self.framers))

    def frame(self, cycle, offset, s, L, gamma):
        for h in self.framers:
            if offset in h.frame_offsets(cycle):
                h.frame(cycle, offset, s, L, gamma)

    def cycle_end(self, cycle, info):
        for h in self.hooks:
            if hasattr(h, "cycle_end"):
                h.cycle_end(cycle, info)


def run(args) -> int:
    import contextlib

    from jamshear.checks import check_range
    from jamshear.commands.common import check_output_path
    from jamshear.io import output_lock

    check_range("checkpoint_interval", args.checkpoint_interval, 0.0, None)
    check_range("log_every", args.log_every, 0, None, integer=True)
    out = check_output_path(args.out, "--out")
    ckpt = None
    if args.protocol != "aqs":
        ckpt = check_output_path(args.checkpoint or (str(out) + ".ckpt"), "--checkpoint")
        if ckpt.resolve() == out.resolve():
            from jamshear.checks import ParameterError

            raise ParameterError(f"--checkpoint={str(ckpt)!r} must differ from --out")
    with contextlib.ExitStack() as locks:
        # one writer per output: a second process on the same --out stops here
        locks.enter_context(output_lock(out, "--out"))
        if ckpt is not None:
            locks.enter_context(output_lock(ckpt, "--checkpoint"))
        if out.exists() and not args.overwrite:
            from jamshear.checks import ParameterError

            raise ParameterError(f"--out={str(out)!r} exists; give --overwrite to replace "
                                 "it, or choose another --out")
        return _run_locked(args, out, ckpt)


def _crossed(args, pk, idx):
    """S packings × G amplitudes: packings tiled G times, γ0 repeated S times."""
    import numpy as np

    G, S = len(args.gamma0), pk.n_samples
    g0 = np.repeat(np.asarray(args.gamma0, np.float64), S)
    return pk.select(np.tile(np.arange(S), G)), g0, [int(i) for i in np.tile(idx, G)]


def _run_locked(args, out, ckpt) -> int:
    import os

    import numpy as np

    from jamshear import __version__
    from jamshear import oscillatory as R
    from jamshear.checks import ParameterError
    from jamshear.commands.common import parse_samples, remove_stale_temporaries
    from jamshear.io import load_checkpoint, packing_hash, read_packings

    pk, pattrs = read_packings(args.packings)
    idx = parse_samples(args.samples, pk.n_samples)
    pk, g0, rows = _crossed(args, pk.select(idx), idx)
    if args.protocol == "aqs":
        if args.dump:
            raise ParameterError("--dump is for --protocol dynamics (AQS has no time steps)")
        return _run_aqs(args, out, pk, g0, rows)
    if args.omega is None:
        raise ParameterError("--omega is required for --protocol dynamics (ω > 0)")
    cfg = R.make_config(
        g0, args.omega, samples=pk.n_samples, dt=args.dt, cycles=args.cycles,
        K=args.K, record_cycles=args.record_cycles, record_phases=args.record_phases,
        skin=args.skin, chunk_steps=args.chunk_steps, dynamics=args.dynamics,
        mass=args.mass, eta=args.eta, integrator=args.integrator, atol=args.atol,
    )
    resume = args.resume
    if resume and not ckpt.exists():
        print(f"no checkpoint at {ckpt}: starting from the beginning")
        resume = False
    cmeta = None
    if resume:  # refuse a foreign checkpoint before any compilation, naming both files
        _, cmeta = load_checkpoint(ckpt)
        if cmeta.get("packing_hash") != packing_hash(pk):
            raise ParameterError(
                f"--resume: checkpoint {str(ckpt)!r} was made from other packings than "
                f"{str(args.packings)!r} (samples {args.samples or 'all'}, gamma0 "
                f"{args.gamma0}); packing hash {str(cmeta.get('packing_hash'))[:12]}… ≠ "
                f"{packing_hash(pk)[:12]}…")
    dump = None
    if args.dump:
        from jamshear.commands.common import check_output_path
        from jamshear.dump import GSDDump
        from jamshear.protocol import oscillation

        check_output_path(args.dump, "--dump")
        n_step = oscillation(cfg.omega, cfg.dt, cfg.cycles).steps_per_cycle
        step = (int(cmeta["cycle"]) * n_step + int(cmeta["offset"])) if resume else None
        dump = GSDDump(args.dump, pk.diameters, n_step=n_step, cycles=cfg.cycles,
                       phases=cfg.record_phases, every=args.dump_every, unit=args.dump_unit,
                       resume_step=step, overwrite=args.overwrite)
    log = (_Log(args.log_every, cfg.cycles)
           if args.log_every and not args.quiet else None)
    hook = _Hooks(dump, log) if (dump or log) else None
    meta = {"packings": str(args.packings), "samples_selected": rows, "version": __version__}
    try:
        result = R.run(pk, cfg, checkpoint=ckpt, resume=resume,
                       checkpoint_interval=args.checkpoint_interval, progress=not args.quiet,
                       meta=meta, hook=hook)
    except ParameterError as e:
        if resume and str(e).startswith("resume:"):
            raise ParameterError(f"--resume from {str(ckpt)!r}: {e}") from None
        raise
    finally:
        if dump is not None:
            dump.close()
    R.write_run(out, result)
    if ckpt.exists():
        os.unlink(ckpt)
    remove_stale_temporaries(ckpt)  # left only by a writer killed with SIGKILL
    remove_stale_temporaries(out)
    d = result.data
    print(f"{'sample':>6} {'packing':>7} {'phi':>7} {'gamma0':>9} {'G_storage':>11} "
          f"{'G_loss':>11} {'dr':>10} {'state':>9} {'N_cc':>5}")
    for b, i in enumerate(rows):
        st = "absorbing" if d["absorbing"][b] else "plastic"
        print(f"{b:>6} {i:>7} {d['phi'][b]:7.4f} {d['gamma0'][b]:9.3g} "
              f"{d['G_storage'][b]:11.5g} {d['G_loss'][b]:11.5g} {d['dr'][b, -1]:10.3e} "
              f"{st:>9} {int(d['N_cc'][b]):>5}")
    print(LEGEND)
    for g in args.gamma0:
        sel = np.asarray(d["gamma0"]) == g
        print(f"gamma0 = {g:g}: mean G' = {np.mean(d['G_storage'][sel]):.5g}, G'' = "
              f"{np.mean(d['G_loss'][sel]):.5g} [k] over {int(np.sum(sel))} samples")
    if args.dump:
        print(f"frames: {dump.paths[0]} ... ({len(dump.paths)} GSD files)")
    print(f"wrote {args.out}")
    return 0


def _run_aqs(args, out, pk, g0, rows) -> int:
    import numpy as np

    from jamshear import __version__
    from jamshear import oscillatory as R
    from jamshear.aqs import run_aqs

    meta = {"packings": str(args.packings), "samples_selected": rows, "version": __version__}
    result = run_aqs(pk, g0, args.cycles, steps_per_cycle=args.steps_per_cycle,
                     K=args.K, ftol=args.ftol, minimizer=args.minimizer, skin=args.skin,
                     record_cycles=args.record_cycles, progress=not args.quiet, meta=meta)
    R.write_run(out, result)
    d = result.data
    for g in args.gamma0:
        sel = np.asarray(d["gamma0"]) == g
        print(f"AQS, {args.steps_per_cycle} strain steps per cycle, gamma0 = {g:g}: mean "
              f"G' = {np.mean(d['G_storage'][sel]):.5g}, G'' = {np.mean(d['G_loss'][sel]):.5g}"
              f" [k], absorbing {np.mean(d['absorbing'][sel]):.2f} (fraction) over "
              f"{int(np.sum(sel))} samples; wrote {args.out}")
    return 0
