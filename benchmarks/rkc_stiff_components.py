"""RKC2 on a stiff linear mode: damping, true local error and the embedded estimate
(issue 15; docs/integrators.md, "What sets the steps of an absorbing cycle").

For y' = λy, y0 = 1 and one step of z = hλ (z < 0), RKC2 gives R_s(z) (its stability
polynomial, from the stage recurrence of :mod:`jamshear.dynamics.rkc`); the true local
error is |R_s(z) − e^z| and the embedded estimate of the stepper,
(12 (y_n − y_{n+1}) + 6 h (f_n + f_{n+1}))/15, is (12 (1 − R) + 6 z (1 + R))/15. The
table shows, for damping ε (default 2/13) and stage counts s, how much of a stiff mode
a step leaves (|R|: not 0 as for the exact flow) and by how much the estimate exceeds
the true error (~1.6–2 as z → 0, growing ∝ |z| for stiff z). With ``--eps`` it also
prints the stability interval β(s)/s² that a larger ε costs (the stage formula's 1.54
is 1/0.65). Pure numpy, a second to run::

    python benchmarks/rkc_stiff_components.py [--eps 0.1538 1 2]
"""

from __future__ import annotations

import argparse
import json

import numpy as np


def R(s: int, z, eps: float):
    """R_s(z) of RKC2 with damping ``eps`` by its stage recurrence (any shape ``z``)."""
    from jamshear.dynamics.rkc import coefficients

    mu, nu, mut, gt, _ = coefficients(s, eps)
    z = np.asarray(z, np.float64)
    y0 = np.ones_like(z)
    ym2, ym1 = y0, y0 + mut[1] * z
    for j in range(2, s + 1):
        y = (1 - mu[j] - nu[j]) * y0 + mu[j] * ym1 + nu[j] * ym2 + mut[j] * z * ym1 \
            + gt[j] * z
        ym2, ym1 = ym1, y
    return ym1


def beta(s: int, eps: float) -> float:
    """The real stability interval [−β, 0] of R_s (first z with |R| > 1, on a fine grid)."""
    z = -np.linspace(0.0, 1.2 * s * s, 120001)
    bad = np.nonzero(np.abs(R(s, z, eps)) > 1 + 1e-12)[0]
    return float(-z[bad[0] - 1]) if len(bad) else float(1.2 * s * s)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--eps", type=float, nargs="*", default=[2.0 / 13.0])
    ap.add_argument("--stages", type=int, nargs="*", default=[4, 8, 16])
    args = ap.parse_args()
    rows = []
    for eps in args.eps:
        for s in args.stages:
            b = beta(s, eps)
            for z in (-0.1, -0.3, -1.0, -3.0, -10.0, -30.0, -0.9 * b):
                if -z > 0.95 * b:
                    continue
                r = float(R(s, z, eps))
                true = abs(r - np.exp(z))
                est = abs((12 * (1 - r) + 6 * z * (1 + r)) / 15)
                rows.append(dict(eps=round(eps, 4), s=s, beta_over_s2=round(b / s**2, 3),
                                 z=round(z, 2), R=round(r, 4), true_error=float(f"{true:.3g}"),
                                 estimate=float(f"{est:.3g}"),
                                 estimate_over_true=round(est / true, 2)))
    print(" eps    s  β/s²      z        R   true err   estimate  est/true")
    for r in rows:
        print(f"{r['eps']:5.3f} {r['s']:3d} {r['beta_over_s2']:5.3f} {r['z']:7.2f} "
              f"{r['R']:8.4f} {r['true_error']:10.3g} {r['estimate']:10.3g} "
              f"{r['estimate_over_true']:8.2f}")
    print(json.dumps(dict(rows=len(rows))))


if __name__ == "__main__":
    main()
