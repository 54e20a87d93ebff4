"""``jamshear prepare``: relaxed jammed packings to an HDF5 file."""

from __future__ import annotations

import argparse


def register(sub) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "prepare",
        help="make relaxed bidisperse packings by slow compression",
        description="Make S relaxed 50:50 bidisperse packings (d0 and d0/1.4) of N disks "
        "at packing fraction phi by compression from phi_start with FIRE relaxation "
        "after every step (docs/model.md §3), and write them to an HDF5 file.",
    )
    p.add_argument("--n", type=int, required=True, help="number of disks N (even, ≥ 2)")
    p.add_argument("--phi", type=float, required=True, help="target packing fraction, 0 < phi < 1")
    p.add_argument("--samples", type=int, default=1, help="number of samples S (default 1)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--out", required=True, help="output HDF5 file")
    p.add_argument("--phi-start", type=float, default=0.80,
                   help="packing fraction of the random start (default 0.80)")
    p.add_argument("--dphi", type=float, default=1e-3,
                   help="compression step near jamming, 0 < dphi ≤ 0.01 (default 1e-3)")
    p.add_argument("--ftol", type=float, default=1e-13,
                   help="final max |F| tolerance in k d0 (default 1e-13)")
    p.add_argument("--phi-j", action="store_true",
                   help="also estimate phi_J per sample by decompression (slower)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    from jamshear.commands.common import check_output_path
    from jamshear.io import output_lock

    check_output_path(args.out, "--out")
    with output_lock(args.out, "--out"):  # one writer per output file
        return _run(args)


def _run(args) -> int:
    import numpy as np

    from jamshear import __version__, packing
    from jamshear.checks import check_range
    from jamshear.commands.common import check_output_path
    from jamshear.io import write_packings

    check_range("seed", args.seed, 0, 2**63 - 1, integer=True)
    check_output_path(args.out, "--out")

    bar = []
    progress = None
    if not args.quiet:
        from tqdm import tqdm

        def progress(p):  # the bar appears once the inputs have been validated
            if not bar:
                bar.append(tqdm(total=round(args.phi - args.phi_start, 6), unit="Δφ",
                                bar_format="{l_bar}{bar}| φ={postfix[0]:.4f}",
                                postfix=[args.phi_start]))
            bar[0].postfix[0] = p
            bar[0].n = round(p - args.phi_start, 6)
            bar[0].refresh()

    pk, st, phi_j = packing.prepare(
        args.n, args.phi, args.samples, args.seed, phi_start=args.phi_start,
        dphi=args.dphi, ftol=args.ftol, with_phi_j=args.phi_j, progress=progress,
    )
    if bar:
        bar[0].close()
    extra = {
        "energy": st.energy, "pressure": st.pressure, "sigma": st.sigma,
        "max_force": st.max_force, "z": st.z, "n_rattlers": st.n_rattlers,
        "n_contacts": st.n_contacts,
        "seed": np.full(args.samples, args.seed, np.int64),
    }
    if phi_j is not None:
        extra["phi_J"] = phi_j
    attrs = {
        "version": __version__, "seed": args.seed, "N": args.n, "k": 1.0, "zeta": 1.0,
        "d0": 1.0, "size_ratio": packing.SIZE_RATIO, "phi_target": args.phi,
        "phi_start": args.phi_start, "dphi": args.dphi, "ftol": args.ftol,
        "minimizer": "jax_md.minimize.fire_descent", "samples": args.samples,
    }
    write_packings(args.out, pk, extra, attrs)
    for s in range(args.samples):
        line = (f"sample {s}: phi={pk.phi[s]:.5f} L={pk.box_size[s]:.6f} "
                f"E={st.energy[s]:.4e} P={st.pressure[s]:.4e} z={st.z[s]:.3f} "
                f"rattlers={int(st.n_rattlers[s])} max|F|={st.max_force[s]:.2e}")
        if phi_j is not None:
            line += f" phi_J={phi_j[s]:.4f}"
        print(line)
    print("units: phi packing fraction; L box side [d0 = large-disk diameter]; E energy "
          "[k d0²]; P pressure [k] (2-d, k = spring constant); z contacts per non-rattler "
          "disk; rattlers: disks with < 3 contacts; max|F| largest force [k d0]")
    print(f"wrote {args.out}")
    return 0
