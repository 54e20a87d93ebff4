"""The driver of ``jamshear reproduce``: plan → run what is missing → draw → report.

``reproduce(scale, out)`` plans the runs a recipe needs (:func:`recipes.plan`), prints
their estimated cost, runs what is missing (each run is one batched run call mixing φ and
γ0 per sample, cached as ``out/runs/<name>.h5`` and resumed from ``out/runs/<name>.ckpt``
after an interruption), then draws every figure (:mod:`jamshear.reproduce.figures`,
``out/<figure>.png``) and writes ``out/report.md`` (:mod:`jamshear.reproduce.report`).
The scales are in :mod:`jamshear.reproduce.recipes` and docs/reproduce.md.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from jamshear.checks import ParameterError
from jamshear.reproduce import figures as RF
from jamshear.reproduce import report as RT
from jamshear.reproduce.recipes import (CPU_COST, FIGURES, RECIPES, RKC_EVALS_PER_CYCLE,
                                        Recipe, Run, cached, estimate,
                                        extra_packings_for, join_packings, needed_jobs,
                                        packing_indices, packings_for, plan,
                                        resolve_figures, run_job, runs_attr)


def reproduce(scale: str = "tiny", out="reproduce", figures=None, *, yes: bool = True,
              recipe: Recipe | None = None, cached_only: bool = False,
              log=print) -> dict:
    """Run what is missing, draw the figures and write ``report.md``.

    Returns ``{"figures": {name: path}, "skipped": {name: why}, "runs": [...],
    "new_runs": int, "report": path, "estimate": ...}``; with ``yes=False`` only the
    estimate is computed and printed (nothing runs) and ``figures`` is empty.
    """
    if recipe is None:
        if scale not in RECIPES:
            raise ParameterError(f"scale={scale!r} is not one of {sorted(RECIPES)}")
        recipe = RECIPES[scale]
    out = Path(out)
    names = resolve_figures(figures)
    jobs = plan(recipe)
    todo = needed_jobs(jobs, names, recipe, out)
    skipped = {}
    if cached_only:
        # draw from the finished runs only: a figure needs every run of its kinds,
        # except the ω and AQS series, where each member (one ω with its extra part,
        # one M) is a complete sample set once all of its runs are finished; a member
        # with an unfinished part is left out whole (its parts hold other packings)
        done = [j for j in todo if cached(j, recipe, out)]
        partial = {_series_member(j) for j in todo if j not in done
                   and set(j.kinds) & set(SERIES_KINDS)}
        for m in sorted(partial, key=str):
            log(f"cached_only: series member (omega, n_c, M) = {m} left out, a part of it "
                "is unfinished")
        for f in names:
            for k in FIGURES[f][0]:
                of_k = [j for j in todo if k in j.kinds]
                fin = [j for j in of_k if j in done and not (
                    k in SERIES_KINDS and _series_member(j) in partial)]
                if not fin or (k not in SERIES_KINDS and len(fin) < len(of_k)):
                    skipped[f] = f"cached_only: the {k} runs are not all finished"
        todo = [j for j in done if any(set(j.kinds) & set(FIGURES[f][0] + FIGURES[f][1])
                                       for f in names if f not in skipped)]
    for f in names:
        missing = [k for k in FIGURES[f][0] if not any(k in j.kinds for j in jobs)]
        if missing:
            skipped[f] = f"needs {missing}, not available in this jamshear"
        elif f == "figS_kelvin_voigt" and min(recipe.omega_gamma0) > 1e-5:
            skipped[f] = (f"the frequency sweep's smallest γ0 is {min(recipe.omega_gamma0):g}: "
                          "no linear-response (γ0 → 0) runs at this scale")
    import jax

    devices = jax.local_device_count()
    est = {j.name: estimate(j, recipe, devices) for j in todo}
    new = [j for j in todo if not cached(j, recipe, out)]
    total = sum(est[j.name]["cpu_seconds"] for j in new)
    log(f"scale {recipe.scale}: {len(todo)} runs ({len(todo) - len(new)} cached), "
        f"{len(names)} figures; overdamped integrator {recipe.integrator}"
        + (f" (atol {recipe.atol:g})" if recipe.integrator == "rkc" else ""))
    for j in todo:
        e = est[j.name]
        ev = e.get("force_evaluations", float("nan"))
        log(f"  {j.name:44s} {e['samples']:4d} samples  {e['steps']:.3g} steps  "
            + (f"{ev:.3g} force evaluations  " if ev == ev else "")
            + f"~{e['cpu_seconds'] / 60:.1f} min"
            + ("  [cached]" if j not in new else ""))
    log(f"estimated wall time of the new runs: ~{total / 60:.1f} min ({total / 3600:.2f} h) "
        f"on {devices} device(s), packings not included, at the CPU cost of CPU_COST "
        f"{CPU_COST} and RKC_EVALS_PER_CYCLE {RKC_EVALS_PER_CYCLE} (one core per device; "
        "jamshear --cpu-devices N uses N cores); a GPU is much faster for large batches")
    result = {"figures": {}, "skipped": skipped, "runs": [], "new_runs": 0,
              "estimate": est, "report": None}
    if not yes:
        log("not running (pass --yes to start)")
        return result
    if new:  # the estimate, kept next to the runs (the measured cost lands in report.md)
        import json

        out.mkdir(parents=True, exist_ok=True)
        (out / f"estimate_{time.strftime('%Y%m%dT%H%M%S')}.json").write_text(json.dumps({
            "scale": recipe.scale, "devices": devices, "total_seconds": total,
            "new": [j.name for j in new], "runs": est, "CPU_COST": CPU_COST,
            "RKC_EVALS_PER_CYCLE": {str(k): v for k, v in RKC_EVALS_PER_CYCLE.items()}},
            indent=1))
    ctx, timings = _ensure(recipe, out, jobs, todo, new, log,
                           partial if cached_only else frozenset())
    result["new_runs"] = len(timings)
    sections = []
    for f in names:
        if f in skipped:
            continue
        t0 = time.time()
        fig, text = getattr(RF, f)(ctx)
        path = out / f"{f}.png"
        fig.savefig(path, dpi=110)
        import matplotlib.pyplot as plt

        plt.close(fig)
        result["figures"][f] = str(path)
        sections.append((f, text, time.time() - t0))
    result["runs"] = [{"name": j.name, "kinds": j.kinds, **est[j.name],
                       "wall_seconds": float(runs_attr(out, j, "wall_seconds")),
                       "measured_force_evaluations": _evaluations(out, j),
                       "new": j.name in timings} for j in todo]
    result["report"] = str(out / "report.md")
    RT.write_report(out / "report.md", recipe, ctx, result, sections)
    log(f"wrote {len(result['figures'])} figures and {result['report']}")
    return result


def context(scale: str = "tiny", out="reproduce-tiny", figures=None, log=print):
    """Run what the figures need (reusing the cache in ``out``) and return the
    :class:`jamshear.reproduce.figures.Context` the figure functions take (notebooks)."""
    recipe = RECIPES[scale]
    out = Path(out)
    jobs = plan(recipe)
    todo = needed_jobs(jobs, resolve_figures(figures), recipe, out)
    new = [j for j in todo if not cached(j, recipe, out)]
    return _ensure(recipe, out, jobs, todo, new, log)[0]


def _series_member(j):
    """The member of an ω or AQS series a job belongs to (an ω with its extra part)."""
    return (j.omega, j.cycles, j.aqs_steps)


def _ensure(recipe, out, jobs, todo, new, log, partial=frozenset()):
    """Run ``new``, then read every job of ``todo`` into the figures' Context; a job is
    left out of the series kinds where its member is in ``partial`` (unfinished parts)."""
    out.mkdir(parents=True, exist_ok=True)
    timings = {}
    by_n = {}  # samples per φ of the main packings of each N
    for j in todo:
        by_n.setdefault(j.N, max(jj.samples for jj in jobs
                                 if jj.N == j.N and not jj.packing_set))
    pks = {N: packings_for(recipe, N, s, out, log) for N, s in by_n.items()}
    for N in by_n:  # the φ0 extras follow the main packings in one index space
        if any(j.N == N and j.packing_set == "extra" for j in todo):
            extra = extra_packings_for(recipe, N, out, log)
            pks[N] = (join_packings(pks[N][0], extra), pks[N][1])
    for j in new:
        log(f"running {j.name} ({', '.join(j.kinds)}) ...")
        timings[j.name] = run_job(j, recipe, pks[j.N][0], by_n[j.N], out, log)
        log(f"  done in {timings[j.name]:.0f} s")
    runs = {}
    for j in todo:
        r = Run(out / "runs" / f"{j.name}.h5", j,
                packing_index=packing_indices(j, recipe, by_n[j.N]))
        for k in j.kinds:
            if k in SERIES_KINDS and _series_member(j) in partial:
                continue
            runs.setdefault(k, []).append(r)
    # one Run per kind, except the frequency sweep and the AQS step series: one Run per ω
    # (its extra part joined to it) and per M
    runs = {k: (_join_series(v) if k in SERIES_KINDS else [Run.joined(v)])
            for k, v in runs.items()}
    phi_j = RF.phi_j_used(recipe, pks[recipe.N][1] if recipe.N in pks else None)
    return RF.Context(recipe, runs, pks, phi_j), timings


SERIES_KINDS = ("omega", "aqs")


def _join_series(runs):
    """Runs of a series kind joined per member (same ω, n_c and M), in the given order."""
    by = {}
    for r in runs:
        by.setdefault(_series_member(r.job), []).append(r)
    return [Run.joined(v) for v in by.values()]


def _evaluations(out, job) -> float:
    """Force evaluations the run spent (all samples; NaN where not recorded: AQS)."""
    from jamshear.result import read_run

    r = read_run(out / "runs" / f"{job.name}.h5")
    ev = r.integrator_force_evaluations
    return float(np.sum(ev)) if ev is not None else float("nan")
