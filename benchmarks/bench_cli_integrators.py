"""RKC against Euler through the whole command line: ``jamshear run`` end to end (issue 15,
"Checked by": its wall time against ``jamshear run`` with Euler).

``bench_integrators.py`` times the engine's chunk on one core, cycle by cycle, which is
the integrators' own cost. A user (and a check) who times ``jamshear run`` also pays what
surrounds it: imports, tracing and compiling (or loading from the persistent cache),
the list build and ρ estimate, the chunk ends of the recorded phases, and writing the
run file. This script runs the command line as a user would, with its defaults (both
cores, 256 recorded phases in each of the last 2 cycles), each call in a fresh Python
process, one integrator after the other:

* ``cold``: an empty compilation cache (``JAMSHEAR_CACHE_DIR`` of its own per integrator),
* ``warm``: the same command again, the cache filled by the cold call.

Reported per call: the wall time of the process, and from JAX's ``jax.monitoring``
events (as ``bench_startup.py``) the time spent compiling (or loading executables) and
tracing + lowering. ``ratio`` = Euler's wall / RKC's for the same kind of call; the
per-cycle ratio without the fixed costs is ``bench_integrators.py``'s.

    python benchmarks/bench_cli_integrators.py --packing results/medium/packings_N1000.h5 \\
        --sample 0 --omega 1e-4 --cycles 3 --json benchmarks/results_s16_cli.json

``--same-process`` runs the integrators' commands one after the other in one Python
process instead (``jamshear.cli.main``, timed around each call; the process's imports
are paid before the first), as the issue's check times RKC "against ``jamshear run``
with Euler in the same process". JAX reads the cache directory once per process, so
here ``cold`` is the first pass over the integrators (one empty cache for the
process) and ``warm`` the second, which finds every program compiled in memory.

``--code DIR`` runs another checkout's ``jamshear`` (put first on ``PYTHONPATH``, the
processes start in a temporary directory) to compare two versions of the same command.

``--limit A B`` scores the run files (the last call of each integrator): each cycle's
G'_1, G''_1 against Euler's Δt → 0 limit 2 G(Δt/2) − G(Δt), from two of
``bench_integrators.py``'s Euler cache files (``--euler-cache``) of the same start, Δt
and Δt/2, and the run's force evaluations. ``--score DIR`` scores the run files that an
earlier ``--keep DIR`` kept, without running anything.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_startup import call  # noqa: E402

# one process, several commands: their ``argv`` lists as JSON on stdin; prints one JSON
# line of the wall times
SAME_PROCESS = r"""
import json, sys, time
calls = json.load(sys.stdin)
from jamshear.cli import main
out = []
for argv in calls:
    t = time.perf_counter()
    rc = main(argv)
    out.append(time.perf_counter() - t)
    if rc:
        sys.exit(rc)
print("BENCH " + json.dumps(out))
"""


def same_process(calls, env, cwd) -> list[float]:
    """Wall times [s] of ``calls`` (argv lists) run in one fresh process."""
    import subprocess

    r = subprocess.run([sys.executable, "-c", SAME_PROCESS], input=json.dumps(calls),
                       env=env, capture_output=True, text=True, cwd=cwd)
    if r.returncode != 0:
        raise SystemExit(f"same-process run failed:\n{r.stderr[-3000:]}")
    return json.loads([x for x in r.stdout.splitlines() if x.startswith("BENCH ")][-1][6:])


def euler_limit(files) -> np.ndarray:
    """``(G'_1, G''_1)`` of Euler's Δt → 0 limit from its cache files at Δt and Δt/2."""
    g = [np.asarray(json.loads(Path(f).read_text())["G"][0], float) for f in files]
    return 2.0 * g[1] - g[0]


def score(run_file, limit) -> dict:
    """Per-cycle errors of ``G'_1, G''_1`` [k] (sample 0) against ``limit``, and the run's
    force evaluations."""
    import h5py

    with h5py.File(run_file, "r") as f:
        g = np.stack([f["G_storage_cycle"][0], f["G_loss_cycle"][0]], axis=-1)  # (C, 2)
        evals = int(f["integrator/force_evaluations"][0])
        atol = f.attrs.get("atol")
    return dict(force_evaluations=evals, atol=None if atol is None else float(atol),
                errors=[[float(x) for x in row] for row in g - limit])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--packing", help="a `jamshear prepare` packing file (required unless --score)")
    ap.add_argument("--sample", default="0", help="--samples of jamshear run (default 0)")
    ap.add_argument("--omega", type=float, default=1e-4)
    ap.add_argument("--gamma0", type=float, default=0.01)
    ap.add_argument("--cycles", type=int, default=3)
    ap.add_argument("--integrators", nargs="+", default=["rkc", "euler"])
    ap.add_argument("--calls", nargs="+", default=["cold", "warm"])
    ap.add_argument("--code", help="checkout whose jamshear runs (default: the installed one)")
    ap.add_argument("--same-process", action="store_true",
                    help="all commands in one process (jamshear.cli.main), in the order given")
    ap.add_argument("--atol", type=float, help="--atol of the rkc calls (default: its default)")
    ap.add_argument("--keep", help="copy the run files of the last call of each integrator here")
    ap.add_argument("--limit", nargs=2, metavar=("DT", "DT2"),
                    help="Euler cache files at Δt and Δt/2: score the run files against "
                         "their Richardson limit")
    ap.add_argument("--score", metavar="DIR", help="only score the run files kept in DIR")
    ap.add_argument("--json", help="write the rows here")
    args = ap.parse_args()
    if args.score:
        if not args.limit:
            raise SystemExit("--score needs --limit")
        lim = euler_limit(args.limit)
        out = {p.stem: score(p, lim) for p in sorted(Path(args.score).glob("*.h5"))}
        print(json.dumps(out, indent=1))
        if args.json:
            Path(args.json).write_text(json.dumps(out, indent=1) + "\n")
        return
    if not args.packing:
        raise SystemExit("--packing is required")
    packing = str(Path(args.packing).resolve())
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        env = dict(os.environ)
        env.pop("JAMSHEAR_NO_CACHE", None)
        if args.code:
            env["PYTHONPATH"] = os.pathsep.join(
                [str(Path(args.code).resolve())] + env.get("PYTHONPATH", "").split(os.pathsep))

        def argv(integ):
            return ["run", packing, "--samples", args.sample, "--gamma0", str(args.gamma0),
                    "--omega", str(args.omega), "--cycles", str(args.cycles),
                    "--integrator", integ, "--out", str(tmp / f"{integ}.h5"),
                    "--overwrite", "--quiet"] + (
                        ["--atol", str(args.atol)] if integ == "rkc" and args.atol else [])

        if args.same_process:
            calls = [argv(integ) for kind in args.calls for integ in args.integrators]
            walls = iter(same_process(calls, dict(env, JAMSHEAR_CACHE_DIR=str(tmp / "cache")),
                                      tmp))
            for kind in args.calls:
                for integ in args.integrators:
                    rows.append(dict(integrator=integ, call=kind, same_process=True,
                                     wall=round(next(walls), 2)))
                    print(json.dumps(rows[-1]), flush=True)
        for integ in [] if args.same_process else args.integrators:
            env["JAMSHEAR_CACHE_DIR"] = str(tmp / f"cache_{integ}")
            for kind in args.calls:
                r = call(argv(integ), env, cwd=tmp)
                rows.append(dict(integrator=integ, call=kind, **{k: round(v, 2) for k, v in r.items()}))
                print(json.dumps(rows[-1]), flush=True)
        if args.limit:
            lim = euler_limit(args.limit)
            scores = {integ: score(tmp / f"{integ}.h5", lim) for integ in args.integrators}
            print(json.dumps(scores), flush=True)
        if args.keep:
            import shutil

            Path(args.keep).mkdir(parents=True, exist_ok=True)
            for integ in args.integrators:
                shutil.copy(tmp / f"{integ}.h5", Path(args.keep) / f"{integ}.h5")
    head = dict(packing=args.packing, sample=args.sample, omega=args.omega,
                gamma0=args.gamma0, cycles=args.cycles, code=args.code,
                same_process=args.same_process, atol=args.atol, load=os.getloadavg()[0])
    for kind in args.calls:
        w = {r["integrator"]: r["wall"] for r in rows if r["call"] == kind}
        if "rkc" in w and "euler" in w:
            head[f"ratio_{kind}"] = round(w["euler"] / w["rkc"], 2)
            print(f"{kind}: Euler {w['euler']:.1f} s / RKC {w['rkc']:.1f} s = "
                  f"{w['euler'] / w['rkc']:.2f}x")
    if args.limit:
        head["scores"] = scores
    if args.json:
        Path(args.json).write_text(json.dumps(dict(head, rows=rows), indent=1) + "\n")


if __name__ == "__main__":
    main()
