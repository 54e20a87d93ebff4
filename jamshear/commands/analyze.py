"""``jamshear analyze``: parse → :func:`jamshear.analyze` → print (docs/analysis.md).

The per-sample results of each run file go to ``RUN.analysis.h5`` next to it
(``kind="analysis"``; ``--out`` for another path, ``--in-place`` for the run file's own
``analysis/`` group, ``--no-write`` for none); the table merges all files by
(φ, γ0, ω), with units, a legend and the yield bracket of γ0 per (φ, ω).
"""

from __future__ import annotations

import argparse
from pathlib import Path


def register(sub) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "analyze",
        help="G', G'', theory G'_T/G''_T, states, N_cc of run files (table, JSON, CSV)",
        description="Analyse run files from `jamshear run`: per sample the first-order "
        "theory G'_T, G''_T (paper Eqs. 14, 15) from fourier/R, a, b, the higher-harmonics "
        "ratio, the state with threshold d_c, the Fourier magnitudes, the LAOS "
        "coefficients and the contact-change split, written to RUN.analysis.h5 next to "
        "each run file (docs/analysis.md); ensemble means ± standard errors are printed "
        "per (phi, gamma0, omega) group, merged over all files, and the yield bracket of "
        "gamma0 per (phi, omega). Python: jamshear.analyze(result).",
    )
    p.add_argument("runs", nargs="+", help="run files (HDF5, kind=run)")
    out = p.add_mutually_exclusive_group()
    out.add_argument("--json", action="store_true", help="print JSON (groups and yield brackets)")
    out.add_argument("--csv", action="store_true", help="print CSV, one row per group")
    p.add_argument("--d-c", type=float, default=None,
                   help="absorbing threshold d_c in d0 (default: the file's d_c, else 1e-4)")
    p.add_argument("--absorbing-only", action="store_true",
                   help="average only over absorbing samples (where the theory applies)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--out", default=None,
                       help="analysis file (one run file only; default RUN.analysis.h5)")
    where.add_argument("--in-place", action="store_true",
                       help="write the analysis/ group into the run file itself")
    where.add_argument("--no-write", action="store_true", help="write no analysis file")
    p.set_defaults(func=run)
    return p


def analysis_path(run_path) -> Path:
    """``RUN.analysis.h5`` next to ``RUN.h5``."""
    p = Path(run_path)
    return p.with_name(p.name[:-3] + ".analysis.h5" if p.name.endswith(".h5")
                       else p.name + ".analysis.h5")


def run(args) -> int:
    import csv
    import json
    import sys

    from jamshear.analysis.report import analyze, write_analysis, write_in_place
    from jamshear.checks import ParameterError, check_range

    if args.d_c is not None:
        check_range("--d-c", args.d_c, 0.0, None, lo_open=True)
    if args.out and len(args.runs) > 1:
        raise ParameterError("--out takes one run file; without it each analysis goes to "
                             "RUN.analysis.h5 next to its run file")
    res = analyze(args.runs, d_c=args.d_c, absorbing_only=args.absorbing_only)
    written = []
    for i, path in enumerate(args.runs):
        if args.in_place:
            write_in_place(path, res, i)
            written.append(path)
        elif not args.no_write:
            target = args.out or analysis_path(path)
            write_analysis(target, res, i, source=path)
            written.append(str(target))
    if args.json:
        print(json.dumps({"groups": res.groups, "yield": res.yields}, indent=1))
    elif args.csv:
        rows = res.groups
        w = csv.DictWriter(sys.stdout, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    else:
        print(res.table())
        for path in written:
            print(f"wrote per-sample analysis to {path}")
    return 0
