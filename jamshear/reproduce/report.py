"""``report.md`` of ``jamshear reproduce``: table formatting, sample statistics and the
report file. Imports nothing else of :mod:`jamshear.reproduce` (the figures use its helpers).
"""

from __future__ import annotations

import numpy as np


def mean_se(x):
    x = np.asarray(x, float)
    if x.size == 0:
        return np.nan, np.nan, 0
    se = x.std(ddof=1) / np.sqrt(x.size) if x.size > 1 else 0.0
    return float(x.mean()), float(se), int(x.size)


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
    return "nan" if not np.isfinite(m) else f"{m:.4g} ± {e:.2g}"


def write_report(path, recipe, ctx, result, sections):
    import dataclasses

    from jamshear.io import atomic_path

    lines = [f"# jamshear reproduce — scale `{recipe.scale}`\n",
             "Parameters (k = d0 = ζ = 1; overdamped Euler in fractional coordinates, "
             "docs/model.md §2):\n", table(["parameter", "value"],
                                   [(k, str(v)) for k, v in dataclasses.asdict(recipe).items()]),
             f"\nφ_J = {ctx.phi_j:.4f} ({ctx.phi_j_note}).\n", "## Runs\n",
             table(["run", "used for", "samples", "steps", "particle-steps",
                     "estimated min", "wall s", "this call"],
                    [(r["name"], ",".join(r["kinds"]), r["samples"], r["steps"],
                      f"{r['particle_steps']:.3g}", r["cpu_seconds"] / 60, r["wall_seconds"],
                      "ran" if r["new"] else "cached") for r in result["runs"]])]
    if result["skipped"]:
        lines += ["\nSkipped figures:\n"] + [f"- {k}: {v}" for k, v in result["skipped"].items()]
    for name, text, sec in sections:
        lines += [f"\n## {name}\n", f"![{name}]({name}.png)\n", text,
                  f"\n(drawn in {sec:.1f} s)\n"]
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(lines))
