"""What a cold `jamshear run` compiles, program by program (session 21: one list build
shared by the integrators' start and the chunk-end observer).

Each call is a fresh process with ``--no-cache`` (nothing from the persistent cache):
``jamshear run PACKINGS --samples 0 --gamma0 0.01 --omega W --cycles 1 --integrator I``,
with JAX's compile log on. Reported per call: the sum of XLA's compile times (its
"Finished XLA compilation" events), the largest programs, and the wall time. ``--code``
takes several checkouts (put first on ``PYTHONPATH``), alternated within each round so
that the machine's drift falls on all of them alike::

    taskset -c 0 python benchmarks/bench_cold_compile.py \\
        --packing results/medium/packings_N256.h5 results/medium/packings_N1000.h5 \\
        --code /tmp/old-checkout . --rounds 3 --json OUT.json
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

WRAPPER = """
import logging, sys
logging.basicConfig(level=logging.WARNING)
logging.getLogger("jax._src.dispatch").setLevel(logging.DEBUG)
import jamshear
print("JAMSHEAR_FROM", jamshear.__file__, file=sys.stderr)
from jamshear.cli import main
sys.exit(main(sys.argv[1:]))
"""
EVENT = re.compile(r"Finished XLA compilation of (\S+) in ([0-9.eE+-]+) sec")


def call(code, argv, cwd):
    """One fresh process in ``cwd`` (not a checkout: ``python -c`` puts the working
    directory ahead of ``PYTHONPATH``): ``(compile times by program [s], wall [s])``."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(Path(code).resolve())]
                                        + env.get("PYTHONPATH", "").split(os.pathsep))
    t = time.perf_counter()
    r = subprocess.run([sys.executable, "-c", WRAPPER, *argv], env=env,
                       capture_output=True, text=True, cwd=cwd)
    wall = time.perf_counter() - t
    if r.returncode != 0:
        raise SystemExit(f"jamshear {' '.join(argv)} failed:\n{r.stderr[-3000:]}")
    where = re.search(r"^JAMSHEAR_FROM (.*)$", r.stderr, re.M)
    if where is None or not Path(where.group(1)).resolve().is_relative_to(
            Path(code).resolve()):
        raise SystemExit(f"--code {code}: the process imported jamshear from "
                         f"{where and where.group(1)}")
    progs: dict[str, float] = {}
    for name, sec in EVENT.findall(r.stderr):
        progs[name] = progs.get(name, 0.0) + float(sec)
    return progs, wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--packing", nargs="+", required=True)
    ap.add_argument("--code", nargs="+", default=["."])
    ap.add_argument("--integrators", nargs="+", default=["rkc", "euler"])
    ap.add_argument("--omega", type=float, default=1e-2)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--json")
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for rnd in range(args.rounds):
            for code in args.code:
                for integ in args.integrators:
                    for pk in args.packing:
                        argv = ["run", str(Path(pk).resolve()), "--samples", "0",
                                "--gamma0", "0.01", "--omega", str(args.omega),
                                "--cycles", "1", "--integrator", integ, "--out",
                                str(Path(tmp) / "run.h5"), "--overwrite", "--quiet",
                                "--no-cache"]
                        progs, wall = call(code, argv, tmp)
                        top = sorted(progs.items(), key=lambda kv: -kv[1])[:4]
                        rows.append(dict(round=rnd, code=code, integrator=integ, packing=pk,
                                         compile=sum(progs.values()), wall=wall,
                                         programs=progs))
                        print(f"{rnd} {code} {integ} {Path(pk).name}: compile "
                              f"{sum(progs.values()):.1f} s, wall {wall:.1f} s; "
                              + ", ".join(f"{k} {v:.2f}" for k, v in top), flush=True)
    print("medians over rounds: compile, wall [s]")
    for code in args.code:
        for integ in args.integrators:
            for pk in args.packing:
                sel = [r for r in rows if (r["code"], r["integrator"], r["packing"])
                       == (code, integ, pk)]
                print(f"  {code} {integ} {Path(pk).name}: "
                      f"{statistics.median(r['compile'] for r in sel):.1f}, "
                      f"{statistics.median(r['wall'] for r in sel):.1f}")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
