"""``jamshear export``: a run file as GSD or extended XYZ frames for OVITO / VMD.

One file per sample (all samples unless ``--sample`` chooses), read through
:func:`jamshear.read_run`. Frames of a sample: the stroboscopic positions at every cycle end (γ = 0, square box),
then the sampled last recorded cycle(s) of ``trajectory/positions`` with the box tilted
by γ = γ0 sin θ. Positions are wrapped into the sheared box B(γ) = L [[1, γ], [0, 1]]
(r = B s with s = r̃/L mod 1; r̃ = L s is the stored non-affine position). GSD uses
HOOMD's box convention (origin at the centre, tilt factor xy = γ, positions
B(γ)(s − ½)); extended XYZ writes ``Lattice`` vectors (L,0,0), (γL,L,0), (0,0,1) and
``Origin`` 0, with per-particle ``radius`` = d/2 and species A (large) / B (small).
"""

from __future__ import annotations

import argparse

import numpy as np


def register(sub) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "export", help="write a run's frames as GSD or extended XYZ (OVITO, VMD)",
        description="Export the samples of a run file, one file each: stroboscopic frames "
        "(γ = 0) and the sampled last-cycle trajectory with the sheared box tilt and the "
        "diameters. GSD needs the optional `gsd` package (pip install 'jamshear[export]').",
    )
    p.add_argument("run", help="run file (HDF5, kind=run)")
    p.add_argument("--format", choices=("gsd", "extxyz"), default="extxyz")
    p.add_argument("--out", default=None,
                   help="output file; with several samples '{sample}' in it is replaced by "
                   "the index, else '.<sample>' goes before the extension "
                   "(default RUN.<sample>.<ext>)")
    p.add_argument("--sample", type=int, nargs="+", default=None,
                   help="sample indices (default: all samples)")
    p.add_argument("--frames", choices=("all", "strobe", "trajectory"), default="all",
                   help="which frames (default all)")
    p.set_defaults(func=run)
    return p


def frames(result, sample=0, which="all"):
    """``(L, diameters (N,), [(label, gamma, positions (N, 2) r̃)])`` of one sample of a
    :class:`jamshear.RunResult` (or a run-file path)."""
    from jamshear.checks import ParameterError
    from jamshear.result import read_run

    path = None
    if not hasattr(result, "gamma0"):
        path, result = result, read_run(result)
    S = result.n_samples
    if not 0 <= sample < S:
        raise ParameterError(f"sample={sample} is outside [0, {S - 1}]")
    L = float(result.box_size[sample])
    diam = np.asarray(result.diameters[sample], float)
    g0 = float(result.gamma0[sample])
    out = []
    if which in ("all", "strobe"):
        for c, r in enumerate(np.asarray(result.strobe_positions[sample])):
            if np.all(np.isfinite(r)):
                out.append((f"cycle_end={c}", 0.0, r))
    if which in ("all", "trajectory") and result.trajectory_positions is not None:
        th = np.asarray(result.trajectory_theta)
        for m, r in enumerate(np.asarray(result.trajectory_positions[sample])):
            if np.all(np.isfinite(r)):
                out.append((f"trajectory={m} theta={th[m]:.6f}", g0 * np.sin(th[m]), r))
    if not out:
        raise ParameterError(f"{path or 'result'}: no frames of kind {which!r} in sample "
                             f"{sample}")
    return L, diam, out


def wrap(r_tilde, L, gamma):
    """Fractional ``s = r̃/L mod 1`` and lab positions ``B(γ) s`` (N, 2)."""
    s = np.mod(np.asarray(r_tilde) / L, 1.0)
    return s, np.stack([L * (s[:, 0] + gamma * s[:, 1]), L * s[:, 1]], axis=-1)


def write_extxyz(path, L, diam, frames_):
    from jamshear.io import atomic_path

    big = diam >= diam.max() - 1e-12
    with atomic_path(path) as tmp, open(tmp, "w") as fh:
        for label, gamma, r in frames_:
            _, x = wrap(r, L, gamma)
            fh.write(f"{len(diam)}\n")
            fh.write(f'Lattice="{L:.10g} 0 0 {gamma * L:.10g} {L:.10g} 0 0 0 1" Origin="0 0 0" '
                     f'Properties=species:S:1:pos:R:3:radius:R:1 pbc="T T F" '
                     f"gamma={gamma:.10g} {label}\n")
            for sp, (px, py), d in zip(np.where(big, "A", "B"), x, diam):
                fh.write(f"{sp} {px:.10f} {py:.10f} 0.0 {d / 2:.10g}\n")


def write_gsd(path, L, diam, frames_):
    try:
        import gsd.hoomd
    except ImportError:
        from jamshear.checks import ParameterError

        raise ParameterError("--format gsd needs the `gsd` package: pip install gsd "
                             "(or pip install 'jamshear[export]'); --format extxyz needs "
                             "nothing extra") from None
    from jamshear.io import atomic_path

    big = diam >= diam.max() - 1e-12
    with atomic_path(path) as tmp:
        with gsd.hoomd.open(str(tmp), "w") as traj:
            for step, (_, gamma, r) in enumerate(frames_):
                s, _ = wrap(r, L, gamma)
                c = s - 0.5
                pos = np.zeros((len(diam), 3), np.float32)
                pos[:, 0] = L * (c[:, 0] + gamma * c[:, 1])
                pos[:, 1] = L * c[:, 1]
                fr = gsd.hoomd.Frame()
                fr.configuration.step = step
                fr.configuration.dimensions = 2
                fr.configuration.box = [L, L, 1.0, gamma, 0.0, 0.0]
                fr.particles.N = len(diam)
                fr.particles.types = ["A", "B"]
                fr.particles.typeid = np.where(big, 0, 1).astype(np.uint32)
                fr.particles.position = pos
                fr.particles.diameter = diam.astype(np.float32)
                traj.append(fr)


def out_path(run_path, out, sample, ext, several: bool) -> str:
    """Output file of one sample (see ``--out``)."""
    if out is None:
        return f"{run_path}.{sample}.{ext}"
    if "{sample}" in out:
        return out.replace("{sample}", str(sample))
    if not several:
        return out
    stem, dot, suffix = out.rpartition(".")
    return f"{stem}.{sample}.{suffix}" if dot else f"{out}.{sample}"


def run(args) -> int:
    from jamshear.checks import ParameterError
    from jamshear.result import read_run

    res = read_run(args.run)
    samples = list(range(res.n_samples)) if args.sample is None else args.sample
    for s in samples:
        if not 0 <= s < res.n_samples:
            raise ParameterError(f"sample={s} is outside [0, {res.n_samples - 1}]")
    ext = "gsd" if args.format == "gsd" else "extxyz"
    for s in samples:
        L, diam, fr = frames(res, s, args.frames)
        out = out_path(args.run, args.out, s, ext, len(samples) > 1)
        (write_gsd if args.format == "gsd" else write_extxyz)(out, L, diam, fr)
        print(f"wrote {len(fr)} frames of sample {s} (N={len(diam)}, L={L:.4g}) to {out}")
    return 0
