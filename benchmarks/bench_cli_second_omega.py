"""What a second frequency costs a cold `jamshear run` (session 20: the RKC chunk and
``init`` take the schedule as data, so one compilation serves every ω and atol).

An empty compilation cache (``JAMSHEAR_CACHE_DIR`` of its own), then two calls, each a
fresh process: ``jamshear run PACKINGS --samples 0 --gamma0 0.01 --cycles 1`` at
``--omega`` A, then at ω B with ``--atol`` C. Reported per call, as in
``bench_startup.py``: compile (JAX's backend compile events; a cache hit counts its
load), trace+lower, and the process's wall time. ``--code DIR`` runs another checkout
(first on ``PYTHONPATH``) to compare two versions::

    python benchmarks/bench_cli_second_omega.py --packing results/medium/packings_N256.h5
    python benchmarks/bench_cli_second_omega.py --packing results/medium/packings_N256.h5 \\
        --code /tmp/old-checkout
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_startup import call  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--packing", required=True, help="a `jamshear prepare` packing file")
    ap.add_argument("--omega", type=float, nargs=2, default=[1e-2, 3e-3])
    ap.add_argument("--atol", type=float, default=1e-9, help="the second call's --atol")
    ap.add_argument("--code", help="checkout whose jamshear runs (default: the installed one)")
    ap.add_argument("--json", help="write the rows here")
    args = ap.parse_args()
    packing = str(Path(args.packing).resolve())
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ, JAMSHEAR_CACHE_DIR=str(Path(tmp) / "cache"))
        env.pop("JAMSHEAR_NO_CACHE", None)
        if args.code:
            env["PYTHONPATH"] = os.pathsep.join(
                [str(Path(args.code).resolve())] + env.get("PYTHONPATH", "").split(os.pathsep))
        base = ["run", packing, "--samples", "0", "--gamma0", "0.01", "--cycles", "1",
                "--quiet"]
        first = call(base + ["--omega", str(args.omega[0]), "--out", f"{tmp}/a.h5"], env, tmp)
        second = call(base + ["--omega", str(args.omega[1]), "--atol", str(args.atol),
                              "--out", f"{tmp}/b.h5"], env, tmp)
    rows = dict(packing=args.packing, code=args.code, omega=args.omega, atol=args.atol,
                first={k: round(v, 2) for k, v in first.items()},
                second={k: round(v, 2) for k, v in second.items()})
    print(json.dumps(rows))
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
