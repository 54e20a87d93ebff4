"""``jamshear merge``: concatenate run files along the sample axis."""

from __future__ import annotations

import argparse


def register(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("merge", help="concatenate run files (same ω, Δt, cycles, K, N)",
                       description="Concatenate run files that share ω, Δt, cycles, K, N and "
                       "recording settings into one run file (samples in the given order).")
    p.add_argument("runs", nargs="+", help="run files")
    p.add_argument("--out", required=True, help="merged run file")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    from jamshear.sweep import merge_runs

    merge_runs(args.runs, args.out)
    print(f"wrote {args.out}")
    return 0
