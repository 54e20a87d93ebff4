"""RKC2 against a ROCK2-type method on test equations (issue 15: "RKC2 or ROCK2, pick by
measurement"; benchmarks/README.md, "Session 22").

The ROCK2-type method is built here from its definition (Abdulle & Medovikov, Numer.
Math. 90 (2001) 1), not from published tables:

    R_s(z) = w(z) Q_{s-2}(z),   w(z) = 1 + A z + B z²  (complex roots: B > A²/4),

with Q_{s-2}(z) = p_{s-2}(x)/p_{s-2}(1), x = 1 + 2z/l, and p_j the monic polynomials
orthogonal on [-1, 1] for the weight w(z(x))²/√(1 − x²) (Stieltjes procedure with
Gauss–Chebyshev quadrature, exact for these degrees). For a given l, (A, B) solve the
second-order conditions R'(0) = 1, R''(0) = 1 by a damped fixed-point iteration; l(s) is
the largest length (bisection) with |R| ≤ 1 on [-l, 0] and |R| ≤ 0.95 beyond 5 % of it
(ROCK2's damping). Stages:

    Y_1 = Y_0 + d_0 h f(Y_0),  Y_{j+1} = a_j Y_j − b_j Y_{j−1} + d_j h f(Y_j)  (j < s−2),
    Y_{m+1} = Y_m + σ h f(Y_m),  Y* = Y_{m+1} + σ h f(Y_{m+1}),
    y_{n+1} = Y* − σ (1 − τ/σ²) h (f(Y_{m+1}) − f(Y_m)),   σ = A/2, τ = B, m = s − 2,

(a_j, b_j, d_j from the recurrence of p_j at x = 1; stage times are the row sums), so
``s`` evaluations per step as for RKC2. The script checks the construction (|R| ≤ 1 from
the stage formulas themselves, local error order 3 on a non-stiff nonlinear equation)
and compares both methods on

* the stability interval per s² (RKC2: the engine's ``s = 1 + ⌊√(1 + 1.54 hρ)⌋``);
* Prothero–Robinson, ``y' = λ (y − φ(t)) + φ'(t)``, φ = sin: a stiff component slaved to
  a slowly moving equilibrium, which is what the sheared packing is between contact
  changes (the affine drive moves the force balance; the fast modes follow it). The
  local error of one step from y = φ(t0), and the embedded estimate of the engine
  (12 (y_n − y_{n+1}) + 6 h (f_n + f_{n+1}))/15.

    python benchmarks/bench_rock2.py [--s-max 40] [--json OUT]
"""

from __future__ import annotations

import argparse
import json

import numpy as np

ETA = 0.95  # damping: |R| ≤ ETA beyond 5 % of the interval


def stieltjes(m, A, B, l):
    """Recurrence (α_j, β_j), j < m, of the monic p_j for w(z(x))²/√(1 − x²) on [-1, 1]."""
    M = 4 * m + 40
    x = np.cos((2 * np.arange(1, M + 1) - 1) * np.pi / (2 * M))
    z = l * (x - 1) / 2
    W = (1 + A * z + B * z * z) ** 2
    al, be = np.zeros(m), np.zeros(m)
    pm, p, nrm_prev = np.zeros(M), np.ones(M), 1.0
    for j in range(m):
        nrm = np.sum(W * p * p)
        al[j] = np.sum(W * x * p * p) / nrm
        be[j] = 0.0 if j == 0 else nrm / nrm_prev
        pm, p, nrm_prev = p, (x - al[j]) * p - be[j] * pm, nrm
    return al, be


def p_at_one(al, be):
    """p_m(1), p_m'(1), p_m''(1) by the recurrence and its derivatives."""
    pm, p, dpm, dp, ddpm, ddp = 0.0, 1.0, 0.0, 0.0, 0.0, 0.0
    for a, b in zip(al, be):
        pn = (1 - a) * p - b * pm
        dpn = p + (1 - a) * dp - b * dpm
        ddpn = 2 * dp + (1 - a) * ddp - b * ddpm
        pm, p, dpm, dp, ddpm, ddp = p, pn, dp, dpn, ddp, ddpn
    return p, dp, ddp


def solve(s, l, A, B, iters=300):
    """(A, B) with R'(0) = 1, R''(0) = 1 for the interval length l."""
    for _ in range(iters):
        al, be = stieltjes(s - 2, A, B, l)
        p, dp, ddp = p_at_one(al, be)
        q1, q2 = (2 / l) * dp / p, (2 / l) ** 2 * ddp / p
        An = 1 - q1
        Bn = (1 - 2 * An * q1 - q2) / 2
        done = abs(An - A) < 1e-15 * (1 + abs(A)) and abs(Bn - B) < 1e-15 * (1 + abs(B))
        A, B = (An, Bn) if done else (0.5 * (A + An), 0.5 * (B + Bn))
        if done:
            break
    return A, B, al, be


def rock_coefficients(s, l, A, B, al, be):
    """Stage coefficients (a, b, d) (m,), σ, τ and stage times c (s + 1,) (c[s] = 1)."""
    m = s - 2
    p = np.zeros(m + 1)
    p[0] = 1.0
    for j in range(m):
        p[j + 1] = (1 - al[j]) * p[j] - be[j] * (p[j - 1] if j else 0.0)
    a = (1 - al) * p[:m] / p[1:]
    b = be * np.r_[0.0, p[: m - 1]] / p[1:]
    d = (2 / l) * p[:m] / p[1:]
    c = np.zeros(s + 1)
    for j in range(m):
        c[j + 1] = a[j] * c[j] - b[j] * (c[j - 1] if j else 0.0) + d[j]
    sig, tau = A / 2, B
    c[m + 1], c[s] = c[m] + sig, 1.0
    return dict(a=a, b=b, d=d, sig=sig, tau=tau, c=c, l=l)


def rock_step(co, f, t, y, h):
    a, b, d, c, sig, tau = (co[k] for k in ("a", "b", "d", "c", "sig", "tau"))
    m = len(a)
    yp, yj = y, y + d[0] * h * f(t, y)
    for j in range(1, m):
        yj, yp = a[j] * yj - b[j] * yp + d[j] * h * f(t + c[j] * h, yj), yj
    fm = f(t + c[m] * h, yj)
    y1 = yj + sig * h * fm
    f1 = f(t + c[m + 1] * h, y1)
    return y1 + sig * h * f1 - sig * (1 - tau / sig**2) * h * (f1 - fm)


def rkc_step(s, f, t, y, h):
    """RKC2 of the engine (jamshear.dynamics.rkc.coefficients, ε = 2/13)."""
    from jamshear.dynamics import rkc

    mu, nu, mut, gt, c = rkc.coefficients(s)
    f0 = f(t, y)
    ys = [y, y + mut[1] * h * f0]
    for j in range(2, s + 1):
        ys.append((1 - mu[j] - nu[j]) * y + mu[j] * ys[j - 1] + nu[j] * ys[j - 2]
                  + mut[j] * h * f(t + c[j - 1] * h, ys[j - 1]) + gt[j] * h * f0)
    return ys[-1]


def build(s_max):
    """ROCK2-type coefficients for s = 3..s_max (continuation in s, bisection in l/s²)."""
    table, A, B, lo_prev = {}, 0.8, 0.35, 0.5
    for s in range(3, s_max + 1):
        def good(c, A, B):
            l = c * s * s
            A, B, al, be = solve(s, l, A, B)
            co = rock_coefficients(s, l, A, B, al, be)
            z = -np.linspace(0, l, 20001)
            r = np.abs(rock_step(co, lambda t, y: z * y, 0.0, np.ones_like(z), 1.0))
            ok = r.max() <= 1 + 1e-9 and r[z < -0.05 * l].max() <= ETA and B > A * A / 4
            return ok, A, B, co

        lo, hi = max(0.3, lo_prev - 0.1), 0.86
        ok, A, B, co = good(lo, A, B)
        assert ok, f"no stable second-order polynomial at s = {s}, l = {lo} s²"
        for _ in range(14):
            mid = 0.5 * (lo + hi)
            ok, A1, B1, co1 = good(mid, A, B)
            if ok:
                lo, A, B, co = mid, A1, B1, co1
            else:
                hi = mid
        table[s], lo_prev = co, lo
    return table


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--s-max", type=int, default=40)
    ap.add_argument("--json")
    args = ap.parse_args()
    table = build(args.s_max)
    rows = []

    for s in sorted(table):
        if s in (3, 5, 10, 20, 40) or s == args.s_max:
            co = table[s]
            # order: one step of y' = z y on polynomial coefficients in z (z · shifts them)
            one = np.zeros(s + 2)
            one[0] = 1.0
            yz = rock_step(co, lambda t, y: np.r_[0.0, y[:-1]], 0.0, one, 1.0)
            beta_rkc = (s * s - 1) / 1.54
            rows.append(dict(kind="stability", s=s, rock2_l_over_s2=co["l"] / s**2,
                             rkc2_l_over_s2=beta_rkc / s**2,
                             rock2_taylor=[float(x) for x in yz[:4]]))
            print(json.dumps(rows[-1]))

    # local error order on a non-stiff, nonlinear, non-autonomous system
    rng = np.random.default_rng(0)
    n = 20
    Q = np.linalg.qr(rng.normal(size=(n, n)))[0]
    J = -(Q * np.logspace(-2, 1, n)) @ Q.T
    g = rng.normal(size=n)
    y0 = rng.normal(size=n)

    def fnl(t, y):
        return J @ y + np.sin(3 * t) * g + 0.3 * np.sin(y)

    def rk4(t, y, h, k=4000):
        dt = h / k
        for _ in range(k):
            k1 = fnl(t, y)
            k2 = fnl(t + dt / 2, y + dt / 2 * k1)
            k3 = fnl(t + dt / 2, y + dt / 2 * k2)
            k4 = fnl(t + dt, y + dt * k3)
            y, t = y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4), t + dt
        return y

    for s in (5, 10):
        for name, step in (("rock2", lambda f, t, y, h: rock_step(table[s], f, t, y, h)),
                           ("rkc2", lambda f, t, y, h: rkc_step(s, f, t, y, h))):
            errs = [float(np.linalg.norm(step(fnl, 0.3, y0, h) - rk4(0.3, y0, h)))
                    for h in (0.04, 0.02, 0.01)]
            rows.append(dict(kind="local error, nonlinear", method=name, s=s,
                             h=[0.04, 0.02, 0.01], err=errs,
                             ratios=[errs[0] / errs[1], errs[1] / errs[2]]))
            print(json.dumps(rows[-1]))

    # Prothero–Robinson: one step from the slow manifold
    L = {s: co["l"] for s, co in table.items()}
    for lam in (-1e2, -1e3, -1e4):
        for h in (0.1, 0.01):
            def f(t, y):
                return lam * (y - np.sin(t)) + np.cos(t)

            t0, z = 0.3, -lam * h
            s_rock = next((s for s in sorted(L) if L[s] >= z), None)
            s_rkc = max(2, 1 + int(np.floor(np.sqrt(1 + 1.54 * z))))
            if s_rock is None or s_rkc > args.s_max:
                continue
            row = dict(kind="Prothero-Robinson", lam=lam, h=h, z=z)
            for name, s, step in (("rock2", s_rock, lambda t, y: rock_step(table[s_rock], f, t, y, h)),
                                  ("rkc2", s_rkc, lambda t, y: rkc_step(s_rkc, f, t, y, h))):
                y0_ = np.sin(t0)
                y1 = step(t0, y0_)
                est = (12 * (y0_ - y1) + 6 * h * (f(t0, y0_) + f(t0 + h, y1))) / 15
                row[name] = dict(s=s, err=float(y1 - np.sin(t0 + h)), est=float(est))
            rows.append(row)
            print(json.dumps(rows[-1]))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)


if __name__ == "__main__":
    main()
