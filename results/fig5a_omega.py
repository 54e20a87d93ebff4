"""Write results/fig5a_omega.txt: the Fourier-mode magnitudes a⁽ⁿ⁾, b⁽ⁿ⁾ (n = 1..K) of
the medium scale's frequency sweep at φ = 0.87, per ω and γ0, over the absorbing samples
(all of them where none is absorbing), as the report's fig5_fourier computes them
(:func:`jamshear.analysis.fourier.magnitudes` of the joined ω runs, extra packings
included). Run from the repository root::

    python results/fig5a_omega.py
"""

from pathlib import Path

import numpy as np

import jamshear
from jamshear.analysis.fourier import magnitudes
from jamshear.reproduce import recipes as RR
from jamshear.reproduce.pipeline import _ensure


def main(out=Path("results/medium"), dest=Path("results/fig5a_omega.txt")):
    jamshear.enable_x64()
    r = RR.RECIPES["medium"]
    jobs = RR.plan(r)
    todo = [j for j in jobs if "omega" in j.kinds and RR.cached(j, r, out)]
    ctx, _ = _ensure(r, out, jobs, todo, [], lambda *a: None)
    lines = ["# omega gamma0 samples (abs: absorbing ones only; all: none absorbing) "
             "a^(1..K) | b^(1..K) [d0]",
             "# from the medium scale's omega runs and their extra parts in "
             "results/medium/runs (phi = 0.87), the magnitudes of "
             "jamshear.analysis.fourier.magnitudes as in the report's fig5_fourier; "
             "written by results/fig5a_omega.py"]
    for run in ctx.omega_runs():
        for g in sorted({g for _, g in run.job.groups}):
            idx = run.idx(ctx.phi0, g, True)
            tag = "abs"
            if idx.size == 0:
                idx, tag = run.idx(ctx.phi0, g), "all"
            a = np.asarray(magnitudes(run.data["fourier/a"][idx]))
            b = np.asarray(magnitudes(run.data["fourier/b"][idx]))
            lines.append(f"{run.job.omega:g} {g:g} {idx.size} {tag} a: "
                         + " ".join(f"{x:.3g}" for x in a) + " | b: "
                         + " ".join(f"{x:.3g}" for x in b))
    dest.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
