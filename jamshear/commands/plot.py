"""``jamshear plot``: a figure of a run file (``jamshear.plot.draw`` of ``read_run``)."""

from __future__ import annotations

import argparse


def register(sub) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "plot", help="draw a run file: moduli, trajectory, lissajous or dr (PNG, PDF, SVG)",
        description="Draw one figure of a run file. moduli: G', G'' against gamma0 and "
        "against the cycle; trajectory: the non-affine loop of one particle (paper Fig. 1); "
        "lissajous: stress-strain loops of the recorded cycles; dr: dr(n) against the "
        "cycle with d_c. Python: jamshear.plot.moduli(result) etc.",
    )
    p.add_argument("run", help="run file (HDF5, kind=run)")
    p.add_argument("--out", required=True, help="image file (format from the extension)")
    p.add_argument("--kind", choices=("moduli", "trajectory", "lissajous", "dr"),
                   default="moduli", help="which figure (default moduli)")
    p.add_argument("--sample", type=int, default=None,
                   help="sample for --kind trajectory (default 0) or lissajous (default: "
                   "the first of each (phi, gamma0) group)")
    p.add_argument("--dpi", type=int, default=150)
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    from jamshear import plot
    from jamshear.checks import ParameterError, check_range
    from jamshear.result import read_run

    res = read_run(args.run)
    kw = {}
    if args.sample is not None:
        if args.kind not in ("trajectory", "lissajous"):
            raise ParameterError("--sample applies to --kind trajectory or lissajous")
        check_range("--sample", args.sample, 0, res.n_samples - 1, integer=True)
        kw = {"sample": args.sample} if args.kind == "trajectory" else {"samples": [args.sample]}
    check_range("--dpi", args.dpi, 10, 2000, integer=True)
    try:
        fig = plot.draw(res, args.kind, **kw)
    except ValueError as e:
        raise ParameterError(f"{args.run}: {e}") from None
    fig.savefig(args.out, dpi=args.dpi)
    print(f"wrote {args.kind} figure of {args.run} to {args.out}")
    return 0
