"""Arrays behind each figure of ``jamshear reproduce`` (from cached run files), the
figure itself (:mod:`jamshear.plot`) and its section of the report.

Each figure function takes a :class:`Context` and returns ``(Figure, markdown)``; the
markdown holds the numbers drawn (ensemble means ± standard errors over samples, with
the sample counts) and a line comparing with the paper.
"""

from __future__ import annotations

import numpy as np

from jamshear import plot as PL
from jamshear.reproduce.recipes import PUBLISHED_PHI_J
from jamshear.reproduce.report import fraction_pm, mean_se, pm, sigmas, table

PAPER_BRACKETS = {0.870: (0.04, 0.08), 0.860: (0.04, 0.05), 0.850: (0.02, 0.03),
                  0.845: (0.01, 0.02)}


def phi_j_used(recipe, phi_j_samples):
    if recipe.phi_j == "packing" and phi_j_samples is not None:
        pj = np.asarray(phi_j_samples, float)
        return float(pj.mean()), (f"per packing: mean of {pj.size} decompressed samples, "
                                  f"{pj.mean():.4f} ± {pj.std(ddof=1) / np.sqrt(pj.size):.4f} (standard error; "
                                  f"sample standard deviation {pj.std(ddof=1):.4f})"
                                  if pj.size > 1 else f"per packing: {pj.mean():.4f}")
    return PUBLISHED_PHI_J, f"published value {PUBLISHED_PHI_J}"


class Context:
    def __init__(self, recipe, runs, packings, phi_j):
        self.recipe, self.runs, self.packings = recipe, runs, packings
        self.phi_j, self.phi_j_note = phi_j
        self.phi0 = max(recipe.phis)

    def run(self, kind):
        return self.runs[kind][0]

    def has(self, kind):
        return bool(self.runs.get(kind))

    def omega_runs(self):
        return sorted(self.runs.get("omega", []), key=lambda r: -r.job.omega)


def _nearest(values, target):
    v = np.asarray(sorted(set(values)), float)
    return float(v[np.argmin(np.abs(np.log(v) - np.log(target)))])


def _sweep_gammas(ctx, kind):
    r = ctx.recipe
    return {"sweep": r.gamma0, "yield": r.yield_gamma0,
            "underdamped": r.underdamped_gamma0 or r.gamma0}[kind]


def _grid(ctx, kind, key, phis, absorbing_only=False, source="data"):
    """(P, G) means, errors, counts and absorbing fractions of ``key`` per (φ, γ0) over
    the recipe's γ0 sweep of that kind (the γ0 → 0 samples of a merged batch excluded)."""
    run = ctx.run(kind)
    gs = sorted(_sweep_gammas(ctx, kind))
    shape = (len(phis), len(gs))
    M, E, F = (np.full(shape, np.nan) for _ in range(3))
    C = np.zeros(shape, int)
    src = run.theory if source == "theory" else run.data
    for a, phi in enumerate(phis):
        for b, g in enumerate(gs):
            idx_all = run.idx(phi, g)
            if idx_all.size == 0:
                continue
            F[a, b] = run.data["absorbing"][idx_all].mean()
            idx = run.idx(phi, g, absorbing_only)
            M[a, b], E[a, b], C[a, b] = mean_se(np.asarray(src[key])[idx])
    return np.asarray(gs), M, E, C, F


def brackets(ctx, phis):
    """Yield brackets per φ from the yield runs (else the sweep) and their source."""
    from jamshear.analysis.states import yield_bracket

    kind = "yield" if ctx.has("yield") else "sweep"
    run = ctx.run(kind)
    gs = np.asarray(sorted(_sweep_gammas(ctx, kind)))
    out = []
    for phi in phis:
        f = [run.data["absorbing"][run.idx(phi, g)].mean() if run.idx(phi, g).size else
             np.nan for g in gs]
        out.append([float(x) for x in yield_bracket(gs, np.asarray(f))])
    return np.asarray(out), f"{kind} run (N={run.job.N}, n_c={run.job.cycles})"


def _bracket_table(phis, br, source):
    def text(lo, hi):
        if np.isfinite(lo) and np.isfinite(hi):
            return f"{lo:g}–{hi:g}"
        if np.isfinite(hi):
            return f"< {hi:g} (below the sweep)"
        return f"> {lo:g} (above the sweep)" if np.isfinite(lo) else "none"

    rows = [(f"{p:.3f}", text(lo, hi),
             "{}–{}".format(*PAPER_BRACKETS.get(round(p, 3), ("?", "?"))))
            for p, (lo, hi) in zip(phis, br)]
    return f"Yield brackets from the {source}:\n\n" + table(
        ["phi", "gamma_c bracket", "paper (N=1000, ω=1e-4, n_c=100)"], rows)


# ------------------------------------------------------------------ main text


def _fig1_choice(ctx):
    run = ctx.run("sweep")
    gs = [g for p, g in run.job.groups if p == ctx.phi0]
    ga, gp = _nearest(gs, 0.02), _nearest(gs, 0.1)
    ia = run.idx(ctx.phi0, ga, True)
    ia = ia[0] if ia.size else run.idx(ctx.phi0, ga)[0]
    ip_all = run.idx(ctx.phi0, gp)
    plastic = ip_all[~run.data["absorbing"][ip_all].astype(bool)]
    ip = plastic[0] if plastic.size else ip_all[0]
    a, b = run.data["fourier/a"][ia], run.data["fourier/b"][ia]
    pa = int(np.argmax(np.linalg.norm(a[1], axis=-1) + np.linalg.norm(b[1], axis=-1)))
    st = run.read("strobe_positions", ip)
    pp = int(np.argmax(np.linalg.norm(st[-1] - st[-2], axis=-1)))
    return run, (ga, ia, pa), (gp, ip, pp)


def _two_cycles(run, sample, particle):
    tr = run.read("trajectory/positions", sample)[:, particle]  # (2T, 2)
    T = tr.shape[0] // 2
    return (tr - tr[0]).reshape(2, T, 2)


def fig1_trajectories(ctx):
    run, (ga, ia, pa), (gp, ip, pp) = _fig1_choice(ctx)
    A, P = _two_cycles(run, ia, pa), _two_cycles(run, ip, pp)
    st = [("absorbing" if run.data["absorbing"][i] else "plastic") for i in (ia, ip)]
    fig = PL.fig1_trajectories(A, P, (f"(a) $\\gamma_0$={ga:g} ({st[0]})",
                                      f"(b) $\\gamma_0$={gp:g} ({st[1]})"))
    rows = [(g, int(i), int(p), s, float(np.linalg.norm(tr[1, -1] - tr[0, -1])),
             float(np.ptp(tr[1], axis=0).max()), float(run.data["dr"][i, -1]))
            for g, i, p, s, tr in ((ga, ia, pa, st[0], A), (gp, ip, pp, st[1], P))]
    text = (f"φ = {ctx.phi0}, ω = {run.job.omega:g}, N = {run.job.N}, n_c = {run.job.cycles}; "
            "one particle of one sample (largest n = 2 Fourier mode when absorbing, largest "
            "last-cycle displacement when plastic).\n\n" + table(
                ["gamma0", "sample", "particle", "state", "|r(end)-r(end of n_c-1)| [d0]",
                 "loop extent [d0]", "dr(n_c) of sample [d0]"], rows)
            + "\nPaper: closed non-trivial loop at γ0 = 0.02, open trajectory at γ0 = 0.1.\n")
    return fig, text


def fig2_storage(ctx):
    phis = list(ctx.recipe.phis)
    gs, G, Ge, C, F = _grid(ctx, "sweep", "G_storage", phis)
    _, GA, GAe, CA, _ = _grid(ctx, "sweep", "G_storage", phis, True)
    _, GT, _, _, _ = _grid(ctx, "sweep", "G_T", phis, True, "theory")
    br, src = brackets(ctx, phis)
    fig = PL.fig2_storage(gs, G, Ge, GT, F, phis, ctx.phi_j, br)
    run = ctx.run("sweep")
    rows = [(f"{p:.3f}", g, _pm_n(G[a, b], Ge[a, b], C[a, b]), _pm_n(GA[a, b], GAe[a, b], CA[a, b]),
             GT[a, b], fraction_pm(run.data["absorbing"][run.idx(p, g)]))
            for a, p in enumerate(phis) for b, g in enumerate(gs) if np.isfinite(F[a, b])]
    text = (f"φ_J = {ctx.phi_j:.4f} ({ctx.phi_j_note}).\n\n"
            "The figure draws G' over all samples (filled) and G'_T over the absorbing "
            "samples only (open symbols): where some samples are plastic the two are not "
            "the same set; the table gives G' over the absorbing samples too, which is what "
            "G'_T is to be compared with.\n\n"
            + table(["phi", "gamma0", "G' ± SE (all, n)", "G' ± SE (absorbing, n)",
                     "G'_T (absorbing)", "fraction absorbing ± binomial SE (k/n)"], rows)
            + "\n" + _bracket_table(phis, br, src)
            + "\nPaper (Fig. 2): G' decreases with γ0 already in the absorbing state (SAS), "
            "G'_T follows G', and G'/√(φ−φ_J) collapses against γ0/(φ−φ_J).\n")
    return fig, text


def _pm_n(m, e, n):
    return "no samples" if not n else f"{pm(m, e)}, {int(n)}"


def _linear(ctx, omegas, cycle=None):
    from jamshear.analysis import linear

    pk = ctx.packings[ctx.recipe.N][0]
    k = list(ctx.recipe.phis).index(ctx.phi0)
    S = ctx.recipe.samples
    pk = pk.select(np.arange(k * S, k * S + S))
    rows = linear.packings_summary(pk, list(omegas), cycle=cycle or 3)
    get = lambda n: np.mean([r[n] for r in rows], axis=0)  # noqa: E731
    return get("G_storage"), get("G_loss"), get("G_storage_from_rest"), get("G_loss_from_rest")


def _omega_series(ctx, gamma0, key, absorbing_only):
    out = []
    for r in ctx.omega_runs():
        g = _nearest([g for _, g in r.job.groups], gamma0)
        idx = r.idx(ctx.phi0, g, absorbing_only)
        if idx.size == 0:
            idx = r.idx(ctx.phi0, g)
        out.append((r.job.omega, *mean_se(r.data[key][idx]), r.data["absorbing"][r.idx(ctx.phi0, g)].mean()))
    return np.asarray(out)


def fig3_loss(ctx):
    phis = list(ctx.recipe.phis)
    gs, Gpp, Ge, C, F = _grid(ctx, "sweep", "G_loss", phis, True)
    _, GT, _, _, _ = _grid(ctx, "sweep", "Gpp_T", phis, True, "theory")
    w = _omega_series(ctx, 0.01, "G_loss", True)
    lw = np.logspace(np.log10(w[:, 0].min()) - 0.5, np.log10(w[:, 0].max()) + 0.5, 30)
    _, lin_gpp, _, _ = _linear(ctx, lw)
    aqs, aqs_txt = None, "no AQS runs (jamshear.aqs missing)"
    if ctx.has("aqs"):
        r = ctx.run("aqs")
        g = _nearest([g for _, g in r.job.groups], 0.01)
        m, e, n = mean_se(r.data["G_loss"][r.idx(ctx.phi0, g)])
        aqs, aqs_txt = m, (f"AQS (ω → 0), γ0 = {g:g}, {ctx.recipe.aqs_steps} strain steps per "
                           f"cycle: G'' = {pm(m, e)} ({n} samples), {sigmas(m, e):.1f} standard "
                           "errors from zero. The AQS G'' depends on the number of strain steps "
                           "per cycle (docs/aqs.md: 64 steps give ≈ 0, 128 give 0.0116 on the "
                           "reference packing at γ0 = 0.01): it is not a converged ω → 0 limit "
                           "until checked in the step count")
    fig = PL.fig3_loss(gs, Gpp, Ge, GT, phis, w[:, 0], w[:, 1], w[:, 2], lw, lin_gpp, aqs)
    rows = [(f"{p:.3f}", g, pm(Gpp[a, b], Ge[a, b]), GT[a, b], int(C[a, b]))
            for a, p in enumerate(phis) for b, g in enumerate(gs)]
    lin_at = np.interp(np.log(w[:, 0]), np.log(lw), lin_gpp)
    rows_w = [(om, pm(m, e), int(n), fa, li, pm(m / li, e / li),
               f"{sigmas(m / li - 1, e / li):.1f}") for (om, m, e, n, fa), li in zip(w, lin_at)]
    text = ("(a) absorbing samples only:\n\n" + table(
        ["phi", "gamma0", "G'' ± SE", "G''_T", "absorbing samples"], rows)
        + f"\n(b) φ = {ctx.phi0}, γ0 = 0.01 (nearest):\n\n" + table(
            ["omega", "G'' ± SE", "samples", "fraction absorbing", "linear response G''",
             "ratio ± SE", "(ratio − 1)/SE"], rows_w)
        + "\nThe ratio's error is the standard error of G'' over samples divided by the "
        "(sample-mean) linear response; a ratio within ~2 SE of 1 is consistent with the "
        "linear (Kelvin–Voigt) response.\n" + f"\n{aqs_txt}.\n\nPaper (Fig. 3): G'' roughly flat in γ0 and φ "
        "in the absorbing state, G''_T ≈ G''; G'' levels off to a non-zero value as ω → 0 "
        "while the linear response (Kelvin–Voigt) goes ∝ ω.\n")
    return fig, text


def fig4_schematic(ctx):
    a1, b1 = (1.0, 0.35), (0.25, -0.5)
    return PL.fig4_schematic(a1, b1), (f"Chosen coefficients a⁽¹⁾ = {a1}, b⁽¹⁾ = {b1} "
                                       "(arbitrary units); no simulation.\n")


def fig5_fourier(ctx):
    from jamshear.analysis.fourier import magnitudes

    runs = ctx.omega_runs()
    main = [r for r in runs if np.isclose(r.job.omega, ctx.recipe.omega)][:1] or runs[:1]
    other = [r for r in runs if r is not main[0]]
    # the paper compares the main ω with a lower one; if none is lower, the next higher
    lower = [r for r in other if r.job.omega < main[0].job.omega]
    pick = main + (lower[-1:] or other[-1:])
    mags, rows = {}, []
    K = ctx.run("sweep").data["fourier/a"].shape[1]
    for r in dict.fromkeys(pick):
        g = _nearest([g for _, g in r.job.groups], 0.01)  # the paper's Fig. 5(a): γ0 = 0.01
        idx = r.idx(ctx.phi0, g, True)
        idx = idx if idx.size else r.idx(ctx.phi0, g)
        an = np.asarray(magnitudes(r.data["fourier/a"][idx]))
        bn = np.asarray(magnitudes(r.data["fourier/b"][idx]))
        mags[f"$\\omega$={r.job.omega:g}"] = (an, bn)
        rows += [(r.job.omega, g, n + 1, an[n], bn[n], idx.size) for n in range(K)]
    run = ctx.run("sweep")
    gs = sorted(_sweep_gammas(ctx, "sweep"))
    a1, b1 = [], []
    for g in gs:
        idx = run.idx(ctx.phi0, g, True)
        idx = idx if idx.size else run.idx(ctx.phi0, g)
        a1.append(mean_se([float(magnitudes(run.data["fourier/a"][i][None])[0]) for i in idx]))
        b1.append(mean_se([float(magnitudes(run.data["fourier/b"][i][None])[0]) for i in idx]))
    a1, b1 = np.asarray(a1), np.asarray(b1)
    fig = PL.fig5_fourier(np.arange(1, K + 1), mags, gs, a1[:, 0], b1[:, 0], a1[:, 1], b1[:, 1])
    rows_b = [(g, a1[j, 0] / g, b1[j, 0] / g, int(a1[j, 2])) for j, g in enumerate(gs)]
    ratio_txt = ""
    if len(mags) == 2:
        (l0, (a0, b0)), (l1, (a1_, b1_)) = mags.items()
        w0, w1 = (float(x.split("=")[1].rstrip("$")) for x in (l0, l1))
        ra, rb = a1_ / a0, b1_ / b0
        ratio_txt = (f"\nRatio of the magnitudes at ω = {w1:g} to those at ω = {w0:g}, "
                     "n = 1…K: a " + ", ".join(f"{x:.2g}" for x in ra) + "; b "
                     + ", ".join(f"{x:.2g}" for x in rb) + ". The paper finds the "
                     "Fourier components nearly independent of ω (its Fig. 5(a): ω = 1e-4 and "
                     "1e-5); a ratio far from 1 says they are not at these ω (the sample sets "
                     "may differ: see the samples column).\n")
    text = ("(a) magnitudes a⁽ⁿ⁾, b⁽ⁿ⁾ at φ = 0.87, γ0 ≈ 0.01 (absorbing samples where any):\n\n" + table(
        ["omega", "gamma0", "n", "a(n)", "b(n)", "samples"], rows) + ratio_txt
        + "\n(b) first harmonic over γ0 (absorbing samples where any):\n\n"
        + table(["gamma0", "a(1)/gamma0", "b(1)/gamma0", "samples"], rows_b)
        + "\nPaper (Fig. 5, φ = 0.87, γ0 = 0.01, ω = 1e-4 and 1e-5): a⁽¹⁾ the largest, higher "
        "modes non-zero, little ω dependence; "
        "a⁽¹⁾/γ0 and b⁽¹⁾/γ0 nearly independent of γ0.\n")
    return fig, text


# ------------------------------------------------------------------ supplement


def figS_moduli_vs_cycles(ctx):
    run = ctx.run("sweep")
    gs = sorted({g for p, g in run.job.groups if p == ctx.phi0})
    sel = list(dict.fromkeys(_nearest(gs, g) for g in (0.02, 0.04, 0.08)))
    G, Ge, H, He, rows = [], [], [], [], []
    for g in sel:
        idx = run.idx(ctx.phi0, g)
        for key, m, e in (("G_storage_cycle", G, Ge), ("G_loss_cycle", H, He)):
            x = run.data[key][idx]
            m.append(x.mean(0))
            e.append(x.std(0, ddof=1) / np.sqrt(len(idx)) if len(idx) > 1 else 0 * x[0])
        rows += [(g, c + 1, G[-1][c], H[-1][c]) for c in range(run.job.cycles)]
    cyc = np.arange(1, run.job.cycles + 1)
    fig = PL.moduli_vs_cycles(cyc, G, Ge, H, He, [f"$\\gamma_0$={g:g}" for g in sel])
    return fig, (f"φ = {ctx.phi0}, N = {run.job.N} (only one N: the N = 4000 comparison of "
                 "Fig. S5 is not run).\n\n" + table(["gamma0", "cycle", "G'", "G''"], rows)
                 + "\nPaper (Fig. S6): steady for n_c ≥ 20.\n")


def figS_dr_vs_cycles(ctx):
    run = ctx.run("yield")
    phi = 0.860 if 0.860 in ctx.recipe.phis else ctx.phi0
    gs = sorted({g for p, g in run.job.groups if p == phi})
    sel = list(dict.fromkeys(_nearest(gs, g) for g in (0.08, 0.04, 0.02)))
    dr = [run.data["dr"][run.idx(phi, g)].mean(0) for g in sel]
    cyc = np.arange(1, run.job.cycles + 1)
    fig = PL.dr_vs_cycles(cyc, dr, [f"$\\gamma_0$={g:g}" for g in sel], run.attrs.get("d_c", 1e-4))
    rows = [(g, c + 1, d[c]) for g, d in zip(sel, dr) for c in range(run.job.cycles)]
    d_c = run.attrs.get("d_c", 1e-4)
    states = [(g, fraction_pm(run.data["absorbing"][run.idx(phi, g)]),
               float(np.max(run.data["dr"][run.idx(phi, g), -1])),
               float(np.median(run.data["dr"][run.idx(phi, g), -1])))
              for g in sel]
    return fig, (f"φ = {phi}, N = {run.job.N}, ensemble mean of dr(n) = min_m dr_m(n). A "
                 "mean of dr can be set by one plastic sample: the per-sample states at "
                 f"n_c (absorbing: dr(n_c) < d_c = {d_c:g}) come first.\n\n"
                 + table(["gamma0", "fraction absorbing ± binomial SE (k/n)",
                          "max dr(n_c) [d0]", "median dr(n_c) [d0]"], states) + "\n"
                 + table(["gamma0", "n", "mean dr [d0]"], rows)
                 + "\nPaper (Fig. S7): dr stays > 0 at γ0 = 0.08, decays to 0 at 0.04 "
                 "(after n_c > 50) and 0.02.\n")


def figS_dr_vs_gamma0(ctx):
    phis = list(ctx.recipe.phis)
    run = ctx.run("yield")
    gs = sorted(_sweep_gammas(ctx, "yield"))
    dr = np.array([[run.data["dr"][run.idx(p, g), -1].mean() if run.idx(p, g).size else np.nan
                    for g in gs] for p in phis])
    fig = PL.dr_vs_gamma0(gs, dr, phis, run.attrs.get("d_c", 1e-4))
    br, src = brackets(ctx, phis)
    rows = [(f"{p:.3f}", g, dr[a, b], fraction_pm(run.data["absorbing"][run.idx(p, g)]),
             float(np.median(run.data["dr"][run.idx(p, g), -1])) if run.idx(p, g).size
             else np.nan)
            for a, p in enumerate(phis) for b, g in enumerate(gs)]
    return fig, (f"N = {run.job.N}, n_c = {run.job.cycles}. A mean of dr can be set by one "
                 "plastic sample, so the per-sample states are given with it.\n\n"
                 + table(["phi", "gamma0", "mean dr(n_c) [d0]",
                          "fraction absorbing ± binomial SE (k/n)", "median dr(n_c) [d0]"],
                         rows) + "\n"
                 + _bracket_table(phis, br, src))


def figS_stress_strain(ctx):
    run, (ga, ia, _), (gp, ip, _) = _fig1_choice(ctx)
    th = run.data["trajectory/theta"]
    panels, rows = [], []
    for g, i in ((ga, ia), (gp, ip)):
        sig = run.read("trajectory/sigma", i)
        T = sig.size // 2
        gam = g * np.sin(th)
        panels.append([(gam[:T], sig[:T], "cycle $n_c-1$"), (gam[T:], sig[T:], "cycle $n_c$")])
        rows.append((g, int(i), float(np.max(sig[T:])), float(np.min(sig[T:])),
                     float(run.data["G_loss"][i])))
    fig = PL.stress_strain(panels, (f"(a) $\\gamma_0$={ga:g}", f"(b) $\\gamma_0$={gp:g}"))
    return fig, (f"φ = {ctx.phi0}, one sample, the two recorded cycles (the paper shows "
                 "several n_c; only the last two are recorded here).\n\n"
                 + table(["gamma0", "sample", "max sigma", "min sigma", "G'' of sample"], rows))


def figS_trajectories_omega(ctx):
    runs = ctx.omega_runs()
    panels, rows = {}, []
    for g_target in (0.01, min(ctx.recipe.omega_gamma0)):
        for r in (runs[0], runs[-1]):
            g = _nearest([g for _, g in r.job.groups], g_target)
            i = r.idx(ctx.phi0, g)[0]
            a = r.data["fourier/a"][i]
            p = int(np.argmax(np.linalg.norm(a[0], axis=-1)))
            tr = r.read("trajectory/positions", i)[:, p]
            last = tr[tr.shape[0] // 2:]
            last = last - last.mean(0)
            panels[f"$\\omega$={r.job.omega:g}, $\\gamma_0$={g:g}"] = last
            rows.append((r.job.omega, g, int(i), p, float(np.ptp(last, 0).max())))
    fig = PL.trajectories_grid(panels)
    return fig, ("Last-cycle r' = r̃ − R of the particle with the largest a⁽¹⁾.\n\n"
                 + table(["omega", "gamma0", "sample", "particle", "extent [d0]"], rows)
                 + "\nPaper (Figs. S11, S12): loops at γ0 = 0.01 persist as ω decreases; at "
                 "γ0 = 1e-7 an ellipse at ω = 1e-3 becomes a line at ω = 1e-5.\n")


def figS_loss_full(ctx):
    phis = [p for p in ctx.recipe.phis if p in (0.870, 0.860)] or list(ctx.recipe.phis)[:2]
    gs, G, Ge, C, F = _grid(ctx, "sweep", "G_loss", phis)
    br, src = brackets(ctx, phis)
    fig = PL.loss_full(gs, G, Ge, F, phis, br)
    rows = [(f"{p:.3f}", g, pm(G[a, b], Ge[a, b]), F[a, b]) for a, p in enumerate(phis)
            for b, g in enumerate(gs)]
    return fig, (table(["phi", "gamma0", "G'' ± SE (all samples)", "fraction absorbing"], rows)
                 + "\n" + _bracket_table(phis, br, src)
                 + "\nPaper (Fig. S13): no clear peak of G'' at yielding (overdamped).\n")


def figS_kelvin_voigt(ctx):
    g0 = min(ctx.recipe.omega_gamma0)
    G = _omega_series(ctx, g0, "G_storage", False)
    H = _omega_series(ctx, g0, "G_loss", False)
    lw = np.logspace(np.log10(G[:, 0].min()) - 0.5, np.log10(G[:, 0].max()) + 0.5, 30)
    lg, lh, _, _ = _linear(ctx, lw)
    ncyc = ctx.omega_runs()[0].job.cycles
    sg, sh, rg, rh = _linear(ctx, G[:, 0], cycle=ncyc)
    fig = PL.kelvin_voigt(G[:, 0], G[:, 1], G[:, 2], H[:, 1], H[:, 2], lw, lg, lh, g0,
                          rest=(G[:, 0], rg, rh))
    rows = [(w, pm(G[j, 1], G[j, 2]), pm(H[j, 1], H[j, 2]), sg[j], sh[j], rg[j], rh[j],
             abs(H[j, 1] / rh[j] - 1)) for j, w in enumerate(G[:, 0])]
    return fig, (f"φ = {ctx.phi0}, γ0 = {g0:g}, n_c = {ncyc}; linear response of the same "
                 "packings (steady, and from rest over cycle n_c).\n\n" + table(
                     ["omega", "G' sim", "G'' sim", "G' linear", "G'' linear",
                      "G' from rest", "G'' from rest", "|G''/from-rest - 1|"], rows)
                 + "\nPaper (Fig. S14): G' ≈ const, G'' ∝ ω at γ0 = 1e-7.\n")


def figS_reconstruction(ctx):
    import jax.numpy as jnp

    from jamshear.analysis.fourier import reconstruct

    run, (ga, ia, pa), _ = _fig1_choice(ctx)
    tr = run.read("trajectory/positions", ia)[:, pa]
    last = tr[tr.shape[0] // 2:]
    R = last.mean(0)
    a = run.data["fourier/a"][ia][:, pa][:, None]  # (K, 1, 2)
    b = run.data["fourier/b"][ia][:, pa][:, None]
    th = np.linspace(0, 2 * np.pi, 60, endpoint=False)
    z = jnp.zeros((1, 2))
    approx = [np.asarray(reconstruct(z, a, 0 * b, th, 1))[:, 0],
              *(np.asarray(reconstruct(z, a, b, th, n))[:, 0] for n in (1, 2, 3))]
    fig = PL.reconstruction(last - R, approx)
    th_rec = run.data["trajectory/theta"][len(last):]
    full = np.asarray(reconstruct(z, a, b, jnp.asarray(th_rec), a.shape[0]))[:, 0]
    err = float(np.max(np.linalg.norm(full - (last - R), axis=-1)))
    rows = [(n + 1, float(np.linalg.norm(a[n, 0])), float(np.linalg.norm(b[n, 0])))
            for n in range(a.shape[0])]
    return fig, (f"Particle of Fig. 1(a) (γ0 = {ga:g}); max deviation of the K = {a.shape[0]} "
                 f"reconstruction from the recorded loop: {err:.3g} d0.\n\n"
                 + table(["n", "|a_i(n)|", "|b_i(n)|"], rows))


def figS_ncc(ctx):
    run = ctx.run("sweep")
    gs = sorted(_sweep_gammas(ctx, "sweep"))
    st = []
    for g in gs:
        idx = run.idx(ctx.phi0, g, True)
        st.append(mean_se(run.data["N_cc"][idx]) if idx.size else (np.nan, np.nan, 0))
    st = np.asarray(st)
    fig = PL.ncc(gs, st[:, 0], st[:, 1])
    return fig, (f"φ = {ctx.phi0}, absorbing samples, N = {run.job.N}.\n\n"
                 + table(["gamma0", "N_cc mean", "SE", "samples"],
                          [(g, *s[:2], int(s[2])) for g, s in zip(gs, st)])
                 + "\nPaper (Fig. S16): N_cc ∝ γ0 (N = 1000).\n")


def figS_theory_components(ctx):
    phis = [ctx.phi0]
    out = {}
    for key in ("G_T1", "G_T2", "G_T3", "G_T4", "Gpp_T1", "Gpp_T2"):
        gs, M, _, _, _ = _grid(ctx, "sweep", key, phis, True, "theory")
        out[key] = M[0]
    names = {"G_T1": "$G'_{T,1}$", "G_T2": "$G'_{T,2}$", "G_T3": "$G'_{T,3}$",
             "G_T4": "$G'_{T,4}$", "Gpp_T1": "$G''_{T,1}$", "Gpp_T2": "$G''_{T,2}$"}
    fig = PL.theory_components(gs, {names[k]: out[k] for k in list(out)[:4]},
                               {names[k]: out[k] for k in list(out)[4:]})
    rows = [(g, *(out[k][j] for k in out)) for j, g in enumerate(gs)]
    ok = np.flatnonzero(np.isfinite(out["G_T1"]))
    measured = ""
    if ok.size >= 2:
        lo, hi = ok[0], ok[-1]
        gt = sum(out[k] for k in ("G_T1", "G_T2", "G_T3", "G_T4"))
        d = {k: out[k][hi] - out[k][lo] for k in ("G_T1", "G_T2", "G_T3", "G_T4")}
        share = out["Gpp_T2"] / (out["Gpp_T1"] + out["Gpp_T2"])
        measured = (f"\nHere, from γ0 = {gs[lo]:g} to {gs[hi]:g}: G'_T changes by "
                    f"{gt[hi] - gt[lo]:.3g}, of which G'_T1 (affine) {d['G_T1']:.3g}, "
                    f"G'_T2 {d['G_T2']:.3g}, G'_T3 {d['G_T3']:.3g}, G'_T4 (non-affine) "
                    f"{d['G_T4']:.3g} (the paper: G'_T1 alone). Share of G''_T2 (the Ψ' "
                    "term) in G''_T per γ0: " + ", ".join(f"{x:.3f}" for x in share[ok])
                    + " (the supplement calls G''_T1, the Ψ term, dominant). The "
                    "absorbing-sample set can change with γ0 (see Fig. 2's table).\n")
    return fig, (f"φ = {ctx.phi0}, absorbing samples.\n\n"
                 + table(["gamma0", *out], rows)
                 + "\nPaper (Figs. S17, S18): G'_T1 and G'_T4 dominant; G'_T1 (an affine "
                 "term) decreases with γ0 while the others are almost independent of it, so "
                 "the paper attributes the softening to the affine G'_T1; G''_T1 dominant and "
                 "nearly independent of γ0.\n" + measured)


def figS_harmonics(ctx):
    run = ctx.run("sweep")
    gs = sorted(_sweep_gammas(ctx, "sweep"))
    Gn, Hn = np.full((3, len(gs)), np.nan), np.full((3, len(gs)), np.nan)
    for j, g in enumerate(gs):
        idx = run.idx(ctx.phi0, g, True)
        if idx.size:
            Gn[:, j] = run.data["G_storage_n"][idx, :3].mean(0)
            Hn[:, j] = run.data["G_loss_n"][idx, :3].mean(0)
    fig = PL.harmonics(gs, Gn, Hn)
    rows = [(g, *Gn[:, j], *Hn[:, j]) for j, g in enumerate(gs)]
    return fig, (f"φ = {ctx.phi0}, absorbing samples.\n\n" + table(
        ["gamma0", "G'_1", "G'_2", "G'_3", "G''_1", "G''_2", "G''_3"], rows)
        + "\nPaper (Figs. S19, S20): G'_n, G''_n for n ≥ 2 negligible in the absorbing state.\n")


def figS_underdamped(ctx):
    phis = list(ctx.recipe.underdamped_phis)
    gs, G, _, _, F = _grid(ctx, "underdamped", "G_storage", phis)
    _, GA, _, _, _ = _grid(ctx, "underdamped", "G_storage", phis, True)
    _, GT, _, _, _ = _grid(ctx, "underdamped", "G_T", phis, True, "theory")
    _, H, _, _, _ = _grid(ctx, "underdamped", "G_loss", phis)
    _, HA, _, _, _ = _grid(ctx, "underdamped", "G_loss", phis, True)
    _, HT, _, _, _ = _grid(ctx, "underdamped", "Gpp_T", phis, True, "theory")
    fig = PL.underdamped(gs, G, GT, H, HT, F, phis, ctx.phi_j)
    run = ctx.run("underdamped")
    rows = [(f"{p:.3f}", g, G[a, b], GA[a, b], GT[a, b], H[a, b], HA[a, b], HT[a, b],
             fraction_pm(run.data["absorbing"][run.idx(p, g)]))
            for a, p in enumerate(phis) for b, g in enumerate(gs)]
    return fig, ("G', G'' over all samples and over the absorbing ones; G'_T, G''_T are over "
                 "the absorbing samples only (compare them with the absorbing columns; the "
                 "figure draws the all-sample G', G'').\n\n"
                 + table(["phi", "gamma0", "G' (all)", "G' (absorbing)", "G'_T", "G'' (all)",
                          "G'' (absorbing)", "G''_T", "fraction absorbing ± binomial SE (k/n)"],
                         rows) + "\nPaper (Figs. S3, S4): same SAS and residual G'' as the "
                 "overdamped model.\n")
