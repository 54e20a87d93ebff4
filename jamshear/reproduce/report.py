"""``report.md`` of ``jamshear reproduce``: table formatting, sample statistics and the
report file. Imports nothing else of :mod:`jamshear.reproduce` (the figures use its helpers).
"""

from __future__ import annotations

import numpy as np


def mean_se(x):
    """``(mean, standard error, n)`` of per-sample values: SE = sample standard deviation
    (ddof = 1) / √n, the "±" of every report table; NaN for a single sample."""
    x = np.asarray(x, float)
    if x.size == 0:
        return np.nan, np.nan, 0
    se = x.std(ddof=1) / np.sqrt(x.size) if x.size > 1 else np.nan
    return float(x.mean()), float(se), int(x.size)


def binomial(flags):
    """``(fraction, binomial standard error √(f(1−f)/n), k, n)`` of per-sample booleans
    (e.g. absorbing). With k = 0 or n the estimate √(f(1−f)/n) is 0: read it with n."""
    f = np.asarray(flags, bool).ravel()
    n, k = int(f.size), int(f.sum())
    if n == 0:
        return np.nan, np.nan, 0, 0
    p = k / n
    return p, float(np.sqrt(p * (1 - p) / n)), k, n


def fraction_pm(flags) -> str:
    """Per-sample states as text: ``"0.75 ± 0.22 (3/4)"``."""
    p, e, k, n = binomial(flags)
    return "no samples" if n == 0 else f"{p:.2g} ± {e:.2g} ({k}/{n})"


def sigmas(m, e) -> float:
    """How many standard errors ``m`` is from zero (NaN without an error)."""
    return float(abs(m) / e) if np.isfinite(e) and e > 0 else float("nan")


def table(header, rows):
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for r in rows:
        out.append("| " + " | ".join(fmt(x) for x in r) + " |")
    return "\n".join(out) + "\n"


def fmt(x):
    if isinstance(x, (float, np.floating)):
        return "nan" if not np.isfinite(x) else f"{x:.4g}"
    return str(x)


def pm(m, e):
    """``"m ± SE"``; a single sample has no error: ``"m (1 sample)"``."""
    if not np.isfinite(m):
        return "nan"
    return f"{m:.4g} ± {e:.2g}" if np.isfinite(e) else f"{m:.4g} (1 sample)"


def write_report(path, recipe, ctx, result, sections):
    import dataclasses

    from jamshear.io import atomic_path

    integ = {"euler": "overdamped explicit Euler (fixed Δt = dt)",
             "rkc": f"overdamped RKC2, adaptive, atol = {recipe.atol:g} d0 "
                    "(docs/integrators.md)"}.get(recipe.integrator, str(recipe.integrator))
    lines = [f"# jamshear reproduce — scale `{recipe.scale}`\n",
             f"Parameters (k = d0 = ζ = 1; {integ}; underdamped: leapfrog at Δt = dt; "
             "fractional coordinates, docs/model.md §2):\n", table(["parameter", "value"],
                                   [(k, str(v)) for k, v in dataclasses.asdict(recipe).items()]),
             f"\nφ_J = {ctx.phi_j:.4f} ({ctx.phi_j_note}).\n",
             "How to read the numbers: every \"±\" is the standard error of the mean over "
             "samples (sample standard deviation / √n, n given); a sample is absorbing when "
             "dr(n_c) < d_c = 1e-4 d0, and the fraction of absorbing samples is given with its "
             "binomial standard error √(f(1−f)/n) and k/n; theory values (G'_T, G''_T and "
             "their components) are means over the absorbing samples only, so compare them "
             "with the absorbing-only G', G''.\n", "## Runs\n",
             table(["run", "used for", "samples", "steps", "force evaluations (estimated)",
                    "force evaluations (run)", "estimated min", "wall s", "this call"],
                   [(r["name"], ",".join(r["kinds"]), r["samples"], r["steps"],
                     f"{r.get('force_evaluations', float('nan')):.3g}",
                     f"{r.get('measured_force_evaluations', float('nan')):.3g}",
                     r["cpu_seconds"] / 60, r["wall_seconds"],
                     "ran" if r["new"] else "cached") for r in result["runs"]])]
    if result["skipped"]:
        lines += ["\nSkipped figures:\n"] + [f"- {k}: {v}" for k, v in result["skipped"].items()]
    for name, text, sec in sections:
        lines += [f"\n## {name}\n", f"![{name}]({name}.png)\n", text,
                  f"\n(drawn in {sec:.1f} s)\n"]
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(lines))
