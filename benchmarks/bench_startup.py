"""Start-up cost of the command line with JAX's persistent compilation cache.

Each command runs twice, each time in a fresh Python process, sharing one fresh cache
directory (``JAMSHEAR_CACHE_DIR``): the first call compiles and fills the cache, the
second finds the compiled executables there. Reported per call, from JAX's own
``jax.monitoring`` duration events:

- ``compile``: XLA backend compilation (``/jax/core/compile/backend_compile_duration``;
  on a cache hit this is the time to load the executable);
- ``trace+lower``: tracing to a jaxpr and lowering to StableHLO (not cached by JAX);
- ``import``: ``import jax`` and ``jamshear.cli`` (not cached; JAX's dependency
  ml_dtypes 0.7.0 alone took 1.1–1.2 s of it, hence the bound ``ml_dtypes<0.7`` in
  pyproject.toml: 0.6.0 loads in 6 ms);
- ``wall``: the whole process (imports, work, writing).

Target (issue 17): the second call spends ≤ 2 s compiling. Usage::

    python benchmarks/bench_startup.py            # run N=32 and analyze of its file
    python benchmarks/bench_startup.py --n 256 --samples 4
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

WRAPPER = r"""
import time
t0 = time.perf_counter()
import atexit, json, sys, jax
totals = {}
def listen(event, duration, **kw):
    totals[event] = totals.get(event, 0.0) + duration
jax.monitoring.register_event_duration_secs_listener(listen)
def report():
    print("BENCH " + json.dumps(totals), file=sys.stderr)
atexit.register(report)
from jamshear.cli import main
totals["import"] = time.perf_counter() - t0
sys.argv = ["jamshear"] + sys.argv[1:]
sys.exit(main())
"""

EVENTS = {
    "compile": ("/jax/core/compile/backend_compile_duration",),
    "trace+lower": ("/jax/core/compile/jaxpr_trace_duration",
                    "/jax/core/compile/jaxpr_to_mlir_module_duration"),
}


def call(argv, env, cwd=None) -> dict:
    """``jamshear ARGV`` in a fresh process: its compile, trace+lower and wall times [s]."""
    t = time.perf_counter()
    r = subprocess.run([sys.executable, "-c", WRAPPER, *argv], env=env, capture_output=True,
                       text=True, cwd=cwd)
    wall = time.perf_counter() - t
    if r.returncode != 0:
        raise SystemExit(f"jamshear {' '.join(argv)} failed:\n{r.stderr[-3000:]}")
    line = [x for x in r.stderr.splitlines() if x.startswith("BENCH ")][-1]
    ev = json.loads(line[6:])
    out = {k: sum(ev.get(e, 0.0) for e in names) for k, names in EVENTS.items()}
    out["import"] = ev.get("import", 0.0)
    out["wall"] = wall
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=32, help="disks per packing (default 32)")
    ap.add_argument("--samples", type=int, default=2, help="packings (default 2)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        env = dict(os.environ, JAMSHEAR_CACHE_DIR=str(tmp / "cache"))
        env.pop("JAMSHEAR_NO_CACHE", None)
        pk = tmp / "pk.h5"
        call(["prepare", "--n", str(args.n), "--phi", "0.87", "--samples",
              str(args.samples), "--seed", "1", "--out", str(pk), "--quiet", "--no-cache"],
             env)
        run = ["run", str(pk), "--gamma0", "0.02", "--omega", "0.5", "--cycles", "2",
               "--record-phases", "16", "--quiet"]
        rows = []
        for i in (1, 2):
            rows.append(("run", i, call(run + ["--out", str(tmp / f"run{i}.h5")], env)))
        for i in (1, 2):
            rows.append(("analyze", i, call(["analyze", str(tmp / "run1.h5")], env)))
        n_files = sum(1 for _ in (tmp / "cache").iterdir())
    print(f"N={args.n}, {args.samples} samples; cache entries after all calls: {n_files}")
    print(f"{'command':>8} {'call':>4} {'import [s]':>11} {'compile [s]':>12} "
          f"{'trace+lower [s]':>16} {'wall [s]':>9}")
    for name, i, r in rows:
        print(f"{name:>8} {i:>4} {r['import']:11.2f} {r['compile']:12.2f} "
              f"{r['trace+lower']:16.2f} {r['wall']:9.1f}")
    for name in ("run", "analyze"):
        first, second = (r for n, _, r in rows if n == name)
        ok = "met" if second["compile"] <= 2.0 else "NOT met"
        print(f"{name}: second call compiles {second['compile']:.2f} s "
              f"(first {first['compile']:.2f} s, {first['compile'] / max(second['compile'], 1e-9):.0f}×"
              f" less); target ≤ 2 s: {ok}")


if __name__ == "__main__":
    main()
