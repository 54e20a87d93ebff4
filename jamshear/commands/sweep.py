"""``jamshear sweep``: a φ × γ0 × ω grid from a TOML file, optionally over many processes."""

from __future__ import annotations

import argparse


def register(sub) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "sweep", help="run a φ × γ0 × ω grid from a TOML file",
        description="Prepare packings per φ and run every φ × γ0 × sample of each ω as one "
        "batch (split by batch_size). Existing outputs are reused, unfinished runs resume. "
        "See jamshear.sweep for the TOML keys.",
    )
    p.add_argument("config", help="sweep TOML file ([sweep] table)")
    p.add_argument("--out", required=True, help="sweep directory")
    p.add_argument("--part", type=int, default=None,
                   help="run only part P of the tasks (0-based; with --parts)")
    p.add_argument("--parts", type=int, default=None, help="number of parts Q")
    p.add_argument("--distributed", action="store_true",
                   help="initialise jax.distributed; part/parts = process index/count")
    p.add_argument("--coordinator", default=None, help="coordinator host:port (with --distributed)")
    p.add_argument("--num-processes", type=int, default=None, help="process count (with --distributed)")
    p.add_argument("--process-id", type=int, default=None, help="this process's id (with --distributed)")
    p.add_argument("--no-merge", action="store_true", help="do not merge the batch files")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    from pathlib import Path

    from jamshear import sweep as SW
    from jamshear.checks import ParameterError

    cfg = SW.load_config(args.config)
    root = Path(args.out)
    barrier = None
    if args.distributed:
        if args.part is not None or args.parts is not None:
            raise ParameterError("--part/--parts and --distributed exclude each other")
        from jamshear.distributed import initialize

        cl = initialize(args.coordinator, args.num_processes, args.process_id)
        part, parts, barrier = cl.part, cl.parts, cl.barrier
    else:
        if (args.part is None) != (args.parts is None):
            raise ParameterError("--part and --parts must be given together")
        part, parts = (args.part, args.parts) if args.parts is not None else (0, 1)
    written = SW.execute(root, cfg, part, parts, progress=not args.quiet, barrier=barrier)
    print(f"part {part}/{parts}: wrote {len(written)} run file(s)")
    if not args.no_merge and part == 0:
        for path in SW.merge_ready(root, cfg):
            print(f"merged {path}")
    return 0
