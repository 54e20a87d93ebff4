"""``jamshear linear``: exact linear response of relaxed packings (docs/model.md §10)."""

from __future__ import annotations

import argparse


def register(sub) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "linear",
        help="exact small-strain moduli G_aff, G_static, G'(ω), G''(ω) from the Hessian",
        description="For every packing of a packing file: dense Hessian by autodiff, "
        "rattlers (< 3 contacts, iteratively) and the two translations removed, then "
        "G_aff, G_static = G'(0) and the overdamped G*(ω) = G_aff − Ξᵀ(H + iωζ)⁻¹Ξ/L² "
        "(steady state, and measured over cycle --cycle of a start from rest). "
        "See docs/linear-response.md.",
    )
    p.add_argument("packings", help="packing file (HDF5, from `jamshear prepare`)")
    p.add_argument("--omega", type=float, nargs="+", default=[1e-1, 1e-2, 1e-3],
                   help="angular frequencies ω τ0 > 0 (default 1e-1 1e-2 1e-3)")
    p.add_argument("--samples", type=int, nargs="+", default=None,
                   help="sample indices to analyse (default: all)")
    p.add_argument("--k", type=float, default=None,
                   help="spring constant (default: the file's attribute k, else 1)")
    p.add_argument("--zeta", type=float, default=None,
                   help="drag coefficient ζ (default: the file's attribute zeta, else 1)")
    p.add_argument("--cycle", type=int, default=3,
                   help="cycle n of the from-rest response to report (default 3)")
    p.add_argument("--json", action="store_true", help="print a JSON list, one object per sample")
    p.set_defaults(func=run)
    return p


LEGEND = ("units: moduli G [k] (k = spring constant), ω [1/τ0] (τ0 = ζ/k), "
          "eigenvalues λ of the Hessian [k], max|F| [k d0]; G_aff affine modulus, G_static "
          "= G'(0); G_storage, G_loss: steady-state G'(ω), G''(ω); 'cycN' columns: the "
          "same measured over cycle N of a start from rest")


def _table(rows) -> str:
    lines = []
    for r in rows:
        lines.append(
            f"sample {r['sample']}: N={r['N']} rattlers={r['n_rattlers']} "
            f"contacts={r['n_contacts']} max|F|={r['max_force']:.1e}  "
            f"G_aff={r['G_aff']:.10g}  G_static={r['G_static']:.10g}  "
            f"λ_min={r['lambda_min']:.6g}  λ_max={r['lambda_max']:.6g}"
        )
        lines.append(f"  {'omega':>10} {'G_storage':>16} {'G_loss':>16}   "
                     f"{'G_storage cyc' + str(r['from_rest_cycle']):>16} "
                     f"{'G_loss cyc' + str(r['from_rest_cycle']):>16}")
        for w, gs, gl, rs, rl in zip(r["omega"], r["G_storage"], r["G_loss"],
                                     r["G_storage_from_rest"], r["G_loss_from_rest"]):
            lines.append(f"  {w:>10.3g} {gs:>16.10g} {gl:>16.10g}   {rs:>16.10g} {rl:>16.10g}")
    lines.append(LEGEND)
    return "\n".join(lines)


def run(args) -> int:
    import json

    from jamshear.analysis import linear as LR
    from jamshear.checks import ParameterError, check_range
    from jamshear.io import read_packings

    omega = [check_range("--omega", w, 0.0, None, lo_open=True) for w in args.omega]
    check_range("--cycle", args.cycle, 1, None, integer=True)
    pk, attrs = read_packings(args.packings)
    k = args.k if args.k is not None else float(attrs.get("k", 1.0))
    zeta = args.zeta if args.zeta is not None else float(attrs.get("zeta", 1.0))
    check_range("--k", k, 0.0, None, lo_open=True)
    check_range("--zeta", zeta, 0.0, None, lo_open=True)
    for i in args.samples or []:
        if not 0 <= i < pk.n_samples:
            raise ParameterError(
                f"--samples index {i} is outside [0, {pk.n_samples - 1}] "
                f"({args.packings} holds {pk.n_samples} samples)")
    rows = LR.packings_summary(pk, omega, k=k, zeta=zeta, cycle=args.cycle,
                               samples=args.samples)
    print(json.dumps(rows, indent=1) if args.json else _table(rows))
    return 0
