"""``jamshear reproduce``: the paper's figures from cached runs (jamshear/reproduce.py)."""

from __future__ import annotations

import argparse


def register(sub) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "reproduce", help="run (or reuse) the paper's simulations and draw its figures",
        description="Plan the runs of a scale (tiny: N=64 in a minute or two; quick: N=256 "
        "at ω=1e-2 plus N=1000 yield runs, ~80 min on 2 cores (every core is used by "
        "default); medium: N=1000 at the paper's ω=1e-3…1e-5 with RKC, a few hours on one "
        "core, resumable; paper: N=1000 at ω=1e-4, a GPU job), print their "
        "estimated cost, run what is not cached in OUT/runs (resuming checkpoints), then "
        "write one PNG per figure and OUT/report.md with the numbers and parameters. "
        "See docs/reproduce.md.",
    )
    p.add_argument("--scale", default="quick", choices=("tiny", "quick", "medium", "paper"),
                   help="recipe (default quick)")
    p.add_argument("--out", default=None, help="output directory (default reproduce-SCALE)")
    p.add_argument("--figures", default="all",
                   help="comma-separated figure names or prefixes (fig1, fig2, figS_ncc, ...); "
                   "default all")
    p.add_argument("--yes", action="store_true",
                   help="start without asking (needed for --scale paper)")
    p.add_argument("--dry-run", action="store_true", help="print the plan and cost, run nothing")
    p.add_argument("--cached-only", action="store_true",
                   help="run nothing: draw the figures whose runs are all finished in OUT/runs "
                   "(the ω and AQS series: those of their runs that are finished)")
    p.add_argument("--list", action="store_true", help="list the figures and exit")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    from jamshear import reproduce as RP

    if args.list:
        for name, (need, use) in RP.FIGURES.items():
            print(f"{name:26s} needs {', '.join(need) or '-'}"
                  + (f" (uses {', '.join(use)} if run)" if use else ""))
        return 0
    yes = not args.dry_run and (args.yes or args.scale != "paper")
    if args.scale == "paper" and not args.yes and not args.dry_run:
        print("scale paper is a GPU-sized job: printing the estimate only (add --yes to run)")
    out = args.out or f"reproduce-{args.scale}"
    res = RP.reproduce(args.scale, out, args.figures, yes=yes, cached_only=args.cached_only)
    for name, why in res["skipped"].items():
        print(f"skipped {name}: {why}")
    return 0
