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
        self._lr = {}  # (N, packing index) -> LinearResponse: one eigensolve per packing

    def linear(self, N, indices, omegas, cycle=3):
        """:func:`jamshear.analysis.linear.summary` at ``omegas`` of the packings
        ``indices`` (into ``packings[N]``: a run's ``packing_index``), in that order; each
        packing's modes are computed once per report (a dense eigensolve: ~20 s at
        N = 1000)."""
        from jamshear.analysis import linear

        pk = self.packings[N][0]
        rows = []
        for i in np.asarray(indices, int).tolist():
            if (N, i) not in self._lr:
                self._lr[(N, i)] = linear.linear_response(pk.positions[i], pk.diameters[i],
                                                          pk.box_size[i])
            rows.append(linear.summary(self._lr[(N, i)], list(omegas), cycle=cycle))
        return rows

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


def _phi0_packings(ctx, gamma0):
    """Packing indices of the frequency sweep's φ0 samples at the γ0 nearest ``gamma0``
    (main and extra parts, every ω: the packings whose G'' the ω series averages)."""
    runs = ctx.omega_runs()
    idx = []
    for r in runs:
        g = _nearest([g for _, g in r.job.groups], gamma0)
        idx.append(r.packing_index[r.idx(ctx.phi0, g)])
    return runs[0].job.N, np.unique(np.concatenate(idx))


def _linear(ctx, omegas, gamma0, cycle=None):
    """Mean exact linear response over the packings of the ω series at ``gamma0``
    (:func:`_phi0_packings`)."""
    N, idx = _phi0_packings(ctx, gamma0)
    rows = ctx.linear(N, idx, omegas, cycle=cycle or 3)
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
    _, lin_gpp, _, _ = _linear(ctx, lw, 0.01)
    aqs, aqs_txt = None, "no AQS runs (jamshear.aqs missing)"
    if ctx.has("aqs"):
        r = _aqs_runs(ctx)[-1]  # the most strain steps per cycle
        g = _nearest([g for _, g in r.job.groups], 0.01)
        m, e, n = mean_se(r.data["G_loss"][r.idx(ctx.phi0, g)])
        series = []
        for ra in _aqs_runs(ctx):
            ma, ea, na = mean_se(ra.data["G_loss"][ra.idx(ctx.phi0, g)])
            series.append(f"{pm(ma, ea)} at M = {ra.job.aqs_steps} ({na} samples)")
        aqs, aqs_txt = m, (f"AQS (ω → 0), γ0 = {g:g}, {r.job.aqs_steps} strain steps per "
                           f"cycle: G'' = {pm(m, e)} ({n} samples), {sigmas(m, e):.1f} standard "
                           "errors from zero. The AQS G'' depends on the number of strain steps "
                           "per cycle M (docs/aqs.md: on the reference packing at γ0 = 0.01, "
                           "64 steps give ≈ 0 and 128 give 0.0116); these runs: "
                           + "; ".join(series))
    fig = PL.fig3_loss(gs, Gpp, Ge, GT, phis, w[:, 0], w[:, 1], w[:, 2], lw, lin_gpp, aqs)
    lin, ex, ex_se = _excess_over_linear(ctx, phis, gs)
    rows = [(f"{p:.3f}", g, pm(Gpp[a, b], Ge[a, b]), GT[a, b], lin[a, b],
             pm(ex[a, b], ex_se[a, b]), f"{ex[a, b] / ex_se[a, b]:+.1f}", int(C[a, b]))
            for a, p in enumerate(phis) for b, g in enumerate(gs)]
    lin_at = np.interp(np.log(w[:, 0]), np.log(lw), lin_gpp)
    rows_w = [(om, pm(m, e), int(n), fa, li, pm(m / li, e / li),
               f"{sigmas(m / li - 1, e / li):.1f}") for (om, m, e, n, fa), li in zip(w, lin_at)]
    text = ("(a) absorbing samples only; G''_lin is the exact linear response of their own "
            f"packings at ω = {ctx.run('sweep').job.omega:g} (docs/model.md §10), the excess "
            "G'' − G''_lin is taken per packing, then averaged:\n\n" + table(
        ["phi", "gamma0", "G'' ± SE", "G''_T", "G''_lin", "G'' − G''_lin ± SE",
         "excess/SE", "absorbing samples"], rows)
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
    lg, lh, _, _ = _linear(ctx, lw, g0)
    ncyc = ctx.omega_runs()[0].job.cycles
    sg, sh, rg, rh = _linear(ctx, G[:, 0], g0, cycle=ncyc)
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
                         rows) + _underdamped_shape(phis, gs, HA, HT)
                 + "\nPaper (Figs. S3, S4): same SAS and residual G'' as the "
                 "overdamped model; G'' does not strongly depend on φ and γ0, and G''_T "
                 "reproduces it.\n")


def _underdamped_shape(phis, gs, HA, HT) -> str:
    """How flat G'' is in γ0 and how close G''_T is, absorbing samples (numbers)."""
    out = []
    for a, p in enumerate(phis):
        ok = np.flatnonzero(np.isfinite(HA[a]) & (HA[a] > 0))
        if ok.size < 2:
            continue
        lo, hi = ok[0], ok[-1]
        dev = np.abs(HT[a, ok] / HA[a, ok] - 1)
        out.append(f"φ = {p:.3f}: absorbing G'' at γ0 = {gs[hi]:g} is {HA[a, hi] / HA[a, lo]:.3g}× "
                   f"that at {gs[lo]:g}; |G''_T/G'' − 1| = "
                   + ", ".join(f"{x:.2f}" for x in dev) + " over γ0 = "
                   + ", ".join(f"{gs[i]:g}" for i in ok) + ".")
    return ("\n" + "\n".join(out) + "\n") if out else ""


# ------------------------------------------------------------------ the residual loss


def _aqs_runs(ctx):
    """AQS runs, fewest strain steps per cycle M first."""
    return sorted(ctx.runs.get("aqs", []), key=lambda r: r.job.aqs_steps or 0)


def _paired_linear(ctx, run, idx, omegas):
    """Exact steady linear-response G'' (docs/model.md §10) of the packings of samples
    ``idx`` of ``run`` at ``omegas``: array (len(idx), W), row s the packing of sample
    idx[s] (``run.packing_index``)."""
    rows = ctx.linear(run.job.N, run.packing_index[np.asarray(idx, int)], omegas)
    return np.array([r["G_loss"] for r in rows]).reshape(len(idx), len(omegas))


def _excess_over_linear(ctx, phis, gs):
    """Per (φ, γ0) of the sweep, over its absorbing samples: the mean exact G''_lin of
    their own packings at the sweep's ω and the mean of G'' − G''_lin (paired per
    packing) with its standard error; ``(lin, ex, ex_se)`` arrays (φ, γ0), NaN where no
    sample is absorbing."""
    run = ctx.run("sweep")
    shape = (len(phis), len(gs))
    lin, ex, ex_se = np.full(shape, np.nan), np.full(shape, np.nan), np.full(shape, np.nan)
    for a, p in enumerate(phis):
        for b, g in enumerate(gs):
            idx = run.idx(p, g)
            keep = np.asarray(run.data["absorbing"][idx]).astype(bool)
            if not keep.any():
                continue
            own = _paired_linear(ctx, run, idx[keep], [run.job.omega])[:, 0]
            lin[a, b] = own.mean()
            ex[a, b], ex_se[a, b], _ = mean_se(np.asarray(run.data["G_loss"][idx])[keep] - own)
    return lin, ex, ex_se


def residual_loss(ctx):
    """The numbers of Fig. 3(b): per γ0 of the frequency sweep and per ω, G'' and the
    excess G'' − G''_lin (paired per packing with the exact linear response of the same
    packing), over all samples and over the absorbing ones; per M, the AQS G''.

    Returns ``(rows, aqs_rows)``: rows ``dict(gamma0, omega, n, n_abs, G, G_se, lin,
    ex, ex_se, ex_abs, ex_abs_se, frac, packings, ex_samples)`` (the last two per sample:
    packing index and G'' − G''_lin), aqs_rows ``dict(gamma0, M, n, G, G_se, frac,
    packings, ex_samples)`` (``ex_samples``: each sample's AQS G'')."""
    runs = ctx.omega_runs()
    rows = []
    for r in runs:
        for g in sorted({g for p, g in r.job.groups if np.isclose(p, ctx.phi0)}):
            idx = r.idx(ctx.phi0, g)
            lin = _paired_linear(ctx, r, idx, [r.job.omega])[:, 0]  # each sample's packing
            ab = r.data["absorbing"][idx].astype(bool)
            G = r.data["G_loss"][idx]
            ex = G - lin
            m, e, n = mean_se(G)
            xm, xe, _ = mean_se(ex)
            am, ae, na = mean_se(ex[ab])
            rows.append(dict(gamma0=g, omega=r.job.omega, n=n, n_abs=na, G=m, G_se=e,
                             lin=float(np.mean(lin)), ex=xm, ex_se=xe,
                             ex_abs=am, ex_abs_se=ae, frac=float(ab.mean()),
                             packings=np.asarray(r.packing_index[idx]), ex_samples=ex,
                             G_samples=np.asarray(G)))
    aqs = []
    for r in _aqs_runs(ctx):
        for g in sorted({g for _, g in r.job.groups}):
            idx = r.idx(ctx.phi0, g)
            m, e, n = mean_se(r.data["G_loss"][idx])
            aqs.append(dict(gamma0=g, M=r.job.aqs_steps, n=n, G=m, G_se=e,
                            frac=float(r.data["absorbing"][idx].mean()),
                            packings=np.asarray(r.packing_index[idx]),
                            ex_samples=np.asarray(r.data["G_loss"][idx])))
    return rows, aqs


def _z(a, ea, b, eb):
    """(a − b) in combined standard errors."""
    s = np.hypot(ea if np.isfinite(ea) else 0.0, eb if np.isfinite(eb) else 0.0)
    return float((a - b) / s) if s > 0 else float("nan")


POWER_LAW_TEST = 0.4  # the exponent of G'' ∝ ω^p the issue saw at N = 256 (1e-3 → 1e-4)


def _paired(lo, nx, key):
    """Per-sample arrays ``lo[key]``, ``nx[key]`` over the packings both rows hold, matched
    by packing index (sorted): ``(a, b)``."""
    a = dict(zip(np.asarray(lo["packings"]).tolist(), np.asarray(lo[key])))
    b = dict(zip(np.asarray(nx["packings"]).tolist(), np.asarray(nx[key])))
    both = sorted(set(a) & set(b))
    return np.asarray([a[k] for k in both], float), np.asarray([b[k] for k in both], float)


def paired_change(lo, nx):
    """Change of the excess from row ``nx`` to row ``lo`` over the packings both hold
    (the same packing at both ω): ``(mean, standard error, pairs)`` of the per-packing
    differences lo − nx; ``(nan, nan, 0)`` without per-sample data."""
    if "packings" not in lo or "packings" not in nx:
        return float("nan"), float("nan"), 0
    a, b = _paired(lo, nx, "ex_samples")
    return mean_se(a - b) if a.size else (float("nan"), float("nan"), 0)


def residual_verdict(rows, aqs) -> list[str]:
    """Sentences with the numbers: does the excess level off between the two lowest ω,
    at what value, against the AQS value of the largest M, and is AQS converged in M.
    Where both ω ran the same packings (≥ 3 of them), the change of the excess is judged
    per packing (:func:`paired_change`: the packing-to-packing scatter cancels),
    otherwise by the two means' combined standard error."""
    out = []
    for g in sorted({r["gamma0"] for r in rows}):
        rs = sorted((r for r in rows if r["gamma0"] == g), key=lambda r: r["omega"])
        if len(rs) < 2:
            continue
        lo, nx = rs[0], rs[1]
        zc = _z(lo["ex"], lo["ex_se"], nx["ex"], nx["ex_se"])
        dm, de, dn = paired_change(lo, nx)
        paired = dn >= 3 and np.isfinite(de) and de > 0
        z = dm / de if paired else zc
        slope = (np.log(nx["G"] / lo["G"]) / np.log(nx["omega"] / lo["omega"])
                 if lo["G"] > 0 and nx["G"] > 0 else float("nan"))
        flat = np.isfinite(z) and abs(z) < 2
        # an excess within 2 SE of zero at both ω is no residual loss, not a plateau
        zero = all(np.isfinite(x["ex_se"]) and abs(x["ex"]) < 2 * x["ex_se"] for x in (lo, nx))
        s = (f"γ0 = {g:g}: excess G'' − G''_lin = {pm(lo['ex'], lo['ex_se'])} at ω = "
             f"{lo['omega']:g} and {pm(nx['ex'], nx['ex_se'])} at {nx['omega']:g} "
             + (f"(change {pm(dm, de)} paired over {dn} packings: {z:+.1f} SE; "
                f"{zc:+.1f} combined SE of the means; " if paired else
                f"(difference {z:+.1f} combined SE; ")
             + f"local slope d ln G''/d ln ω = {slope:.2f}): "
             + ("consistent with zero at both ω (G'' is the linear response)" if zero else
                "consistent with a plateau" if flat else "not levelled off")
             + f" at these {lo['n']} samples")
        if paired and not zero and "G_samples" in lo and "G_samples" in nx:
            # the fall G'' ∝ ω^0.4 (N = 256, 1e-3 → 1e-4) continued to the lowest
            # ω, tested per packing: G''(lo) − (ω_lo/ω_nx)^0.4 G''(nx)
            f = (lo["omega"] / nx["omega"]) ** POWER_LAW_TEST
            a, b = _paired(lo, nx, "G_samples")
            pm_, pe_, pn_ = mean_se(a - f * b)
            s += (f"; G'' ∝ ω^{POWER_LAW_TEST:g} continued from ω = {nx['omega']:g} is "
                  f"{pm_ / pe_:.1f} SE from the data (per packing, G''(lo) − "
                  f"{f:.3g} G''(next) = {pm(pm_, pe_)}, {pn_} packings)")
        if flat and not zero and lo["ex"] > 0:  # how large a change the data still allow
            bound = abs(dm if paired else lo["ex"] - nx["ex"]) + 2 * (
                de if paired else np.hypot(lo["ex_se"], nx["ex_se"]))
            s += (f"; the change over the decade is at most {bound:.2g} (2 SE), "
                  f"{100 * bound / lo['ex']:.0f} % of the excess at ω = {lo['omega']:g}")
        a = [x for x in aqs if np.isclose(x["gamma0"], g)]
        if a:
            top = max(a, key=lambda x: x["M"])
            za = _z(lo["ex"], lo["ex_se"], top["G"], top["G_se"])
            s += (f"; AQS (M = {top['M']}) G'' = {pm(top['G'], top['G_se'])}, the excess at "
                  f"ω = {lo['omega']:g} is {za:+.1f} combined SE from it")
        out.append(s + ".")
    for g in sorted({x["gamma0"] for x in aqs}):
        a = sorted((x for x in aqs if np.isclose(x["gamma0"], g)), key=lambda x: x["M"])
        if len(a) >= 2:
            zc = _z(a[-1]["G"], a[-1]["G_se"], a[-2]["G"], a[-2]["G_se"])
            dm, de, dn = paired_change(a[-1], a[-2])  # the same packings at every M
            paired = dn >= 3 and np.isfinite(de) and de > 0
            z = dm / de if paired else zc
            moved = [f"{x:+.2g}" for x in np.subtract(*_paired(a[-1], a[-2], "ex_samples"))]
            out.append(f"AQS at γ0 = {g:g}: G'' = " + ", ".join(
                f"{pm(x['G'], x['G_se'])} (M = {x['M']})" for x in a)
                + f"; from M = {a[-2]['M']} to {a[-1]['M']} it changes by "
                + (f"{pm(dm, de)} paired over {dn} packings ({z:+.1f} SE; per packing "
                   f"{', '.join(moved)}), {zc:+.1f} combined SE of the means ("
                   if paired else f"{zc:+.1f} combined SE (")
                + ("no change resolved at these samples, which does not show convergence"
                   if np.isfinite(z) and abs(z) < 2 else "not converged in M") + ").")
    return out


def fig3b_residual(ctx):
    rows, aqs = residual_loss(ctx)
    plt = PL._plt()
    fig, ax = plt.subplots(1, 3, figsize=(14.0, 4.2), layout="constrained")
    gs = sorted({r["gamma0"] for r in rows})
    cols = PL._colors(len(gs))
    ws = np.array(sorted({r["omega"] for r in rows}))
    lw = np.logspace(np.log10(ws.min()) - 0.3, np.log10(ws.max()) + 0.3, 25)
    _, lin_gpp, _, _ = _linear(ctx, lw, 0.01)  # the packings of the γ0 = 0.01 series
    for c, g in zip(cols, gs):
        rs = sorted((r for r in rows if r["gamma0"] == g), key=lambda r: r["omega"])
        w = [r["omega"] for r in rs]
        ax[0].errorbar(w, [r["G"] for r in rs], yerr=[r["G_se"] for r in rs], fmt="o-",
                       color=c, capsize=2, label=f"$\\gamma_0$={g:g}")
        ax[1].errorbar(w, [r["ex"] for r in rs], yerr=[r["ex_se"] for r in rs], fmt="o-",
                       color=c, capsize=2, label=f"$\\gamma_0$={g:g}")
        for x in (x for x in aqs if np.isclose(x["gamma0"], g)):
            ax[1].errorbar([ws.min() / 10 ** (0.3 + 0.15 * np.log2(x["M"] / 64))], [x["G"]],
                           yerr=[x["G_se"]], fmt="s", mfc="none", color=c, capsize=2)
    ax[0].plot(lw, lin_gpp, "k--", lw=1,
               label="$G''_{lin}$ (exact; mean of the $\\gamma_0$=0.01 packings)")
    ax[0].set(xscale="log", yscale="log", xlabel=r"$\omega\tau_0$", ylabel=r"$G''$ [$k$]",
              title=f"(a) $\\phi$ = {ctx.phi0}, N = {ctx.omega_runs()[0].job.N}")
    ax[0].legend(fontsize=8)
    ax[1].axhline(0, color="k", lw=0.5)
    ax[1].set(xscale="log", xlabel=r"$\omega\tau_0$ (open squares: AQS, M = 64, 128, … "
              r"left of the data)", ylabel=r"$G'' - G''_{lin}$ [$k$]",
              title="(b) excess over the linear response")
    ax[1].legend(fontsize=8)
    for c, g in zip(PL._colors(len({x["gamma0"] for x in aqs}) or 1),
                    sorted({x["gamma0"] for x in aqs})):
        a = sorted((x for x in aqs if np.isclose(x["gamma0"], g)), key=lambda x: x["M"])
        ax[2].errorbar([x["M"] for x in a], [x["G"] for x in a], yerr=[x["G_se"] for x in a],
                       fmt="s-", color=c, capsize=2, label=f"AQS $\\gamma_0$={g:g}")
        lo = [r for r in rows if np.isclose(r["gamma0"], g)]
        if lo:
            lo = min(lo, key=lambda r: r["omega"])
            ax[2].axhspan(lo["ex"] - lo["ex_se"], lo["ex"] + lo["ex_se"], color=c, alpha=0.2,
                          label=f"excess at $\\omega$={lo['omega']:g} (±SE)")
    ax[2].axhline(0, color="k", lw=0.5)
    ax[2].set(xscale="log", xlabel="AQS strain steps per cycle M", ylabel=r"$G''$ [$k$]",
              title="(c) AQS limit against M")
    ax[2].legend(fontsize=8)
    t1 = table(["gamma0", "omega", "G'' ± SE (all)", "G''_lin (same packings)",
                "G''/G''_lin", "G'' − G''_lin ± SE (all)", "G'' − G''_lin ± SE (absorbing, n)",
                "fraction absorbing", "samples"],
               [(r["gamma0"], r["omega"], pm(r["G"], r["G_se"]), r["lin"],
                 r["G"] / r["lin"], pm(r["ex"], r["ex_se"]),
                 _pm_n(r["ex_abs"], r["ex_abs_se"], r["n_abs"]), r["frac"], r["n"])
                for r in sorted(rows, key=lambda r: (r["gamma0"], -r["omega"]))])
    t2 = table(["gamma0", "M (strain steps per cycle)", "AQS G'' ± SE", "fraction absorbing",
                "samples"], [(x["gamma0"], x["M"], pm(x["G"], x["G_se"]), x["frac"], x["n"])
                             for x in aqs]) if aqs else "No AQS runs.\n"
    verdict = residual_verdict(rows, aqs)
    text = (f"φ = {ctx.phi0}. G''_lin is the exact steady linear response of each packing "
            "(jamshear.analysis.linear, docs/model.md §10); the excess is taken per packing "
            "(G'' of a sample minus G''_lin of its own packing), then averaged. The AQS runs "
            "start from the same packings; their G'' is the hysteresis of the last cycle.\n\n"
            + t1 + "\nAQS limit (ω → 0) against the number of strain steps per cycle:\n\n" + t2
            + "\nVerdict (from the tables):\n\n" + "\n".join(f"- {v}" for v in verdict)
            + "\n\nPaper (Fig. 3(b)): in the absorbing state G'' levels off to a non-zero "
            "value as ω → 0, far above the linear response (∝ ω).\n")
    return fig, text


def energy_balance(run):
    """Per sample and cycle of an (underdamped or overdamped) run, in units of
    π γ0² L² (so that W reads as the cycle's G''): work W, dissipation D, ΔU, ΔK and the
    closure W − D − ΔU − ΔK. Returns a dict of (S, C) arrays."""
    d = run.data
    L2 = np.asarray(d["box_size"], float) ** 2
    g0 = np.asarray(d["gamma0"], float)
    norm = (np.pi * g0 ** 2 * L2)[:, None]
    W, D = d["energy/work"], d["energy/dissipated"]
    U = d["energy/potential"]
    K = d.get("energy/kinetic")
    dU = np.diff(U, axis=1)
    dK = np.diff(K, axis=1) if K is not None and np.all(np.isfinite(K)) else 0 * dU
    return {"W": W / norm, "D": D / norm, "dU": dU / norm, "dK": dK / norm,
            "closure": (W - D - dU - dK) / norm, "G_loss_cycle": d["G_loss_cycle"]}


def sign_reliable_after(Gc) -> int:
    """First cycle c (1-based) from which every sample's per-cycle G'' is > 0 in every
    later cycle; C + 1 if the last cycle still has a negative one."""
    ok = np.all(np.asarray(Gc) > 0, axis=0)  # (C,)
    c = len(ok)
    while c > 0 and ok[c - 1]:
        c -= 1
    return c + 1


def figS_energy_balance(ctx):
    run = ctx.run("underdamped")
    eb = energy_balance(run)
    gs = sorted({g for _, g in run.job.groups})
    phis = sorted({p for p, _ in run.job.groups}, reverse=True)
    C = eb["W"].shape[1]
    cyc = np.arange(1, C + 1)
    plt = PL._plt()
    g_small = min(gs)
    fig, ax = plt.subplots(1, 2, figsize=(10.0, 4.0), layout="constrained")
    idx = run.idx(phis[0], g_small)
    for n, i in enumerate(idx):
        ax[0].plot(cyc, eb["W"][i], "o-", color=f"C{n}", label=f"sample {n}: W" if n < 4 else None)
        ax[0].plot(cyc, eb["D"][i], "s--", mfc="none", color=f"C{n}",
                   label="D" if n == 0 else None)
        ax[0].plot(cyc, eb["dU"][i] + eb["dK"][i], "^:", color=f"C{n}",
                   label="ΔU + ΔK" if n == 0 else None)
    ax[0].axhline(0, color="k", lw=0.5)
    ax[0].set(xlabel="cycle", ylabel=r"energy / $(\pi\gamma_0^2 L^2)$ [$k$]",
              title=f"(a) $\\phi$={phis[0]}, $\\gamma_0$={g_small:g}: W = D + ΔU + ΔK")
    ax[0].legend(fontsize=7)
    for c, g in zip(PL._colors(len(gs)), gs):
        i = run.idx(phis[0], g)
        ax[1].plot(cyc, np.mean(eb["W"][i] < 0, axis=0), "o-", color=c,
                   label=f"$\\gamma_0$={g:g}")
    ax[1].set(xlabel="cycle", ylabel="fraction of samples with G''(cycle) < 0",
              ylim=(-0.05, 1.05), title="(b) negative per-cycle G''")
    ax[1].legend(fontsize=8)
    rows = []
    for p in phis:
        for g in gs:
            i = run.idx(p, g)
            if not i.size:
                continue
            for c in range(C):
                rows.append((f"{p:.3f}", g, c + 1, pm(*mean_se(eb["W"][i, c])[:2]),
                             pm(*mean_se(eb["D"][i, c])[:2]),
                             pm(*mean_se(eb["dU"][i, c] + eb["dK"][i, c])[:2]),
                             float(np.max(np.abs(eb["closure"][i, c]))),
                             f"{int(np.sum(eb['W'][i, c] < 0))}/{i.size}"))
    rel = [(f"{p:.3f}", g, sign_reliable_after(eb["W"][run.idx(p, g)]), C)
           for p in phis for g in gs if run.idx(p, g).size]
    text = (f"ω = {run.job.omega:g}, N = {run.job.N}, {run.job.dynamics}, started from rest "
            "(p = 0) at the prepared packing. Per cycle, in units of π γ0² L² so that the "
            "work W is that cycle's G'' (W = L² ∮σ dγ = π γ0² L² G''): W = D + ΔU + ΔK, "
            "with D the dashpot dissipation, ΔU the change of the elastic energy and ΔK of "
            "the kinetic energy over the cycle (γ = 0 at both ends). G'' < 0 means W < 0: "
            "the cycle returned more than it dissipated, from energy stored at the start "
            "(ΔU + ΔK < −D).\n\n"
            + table(["phi", "gamma0", "cycle", "W = G''(cycle) ± SE", "D ± SE",
                     "ΔU + ΔK ± SE", "max |W − D − ΔU − ΔK|", "samples with W < 0"], rows)
            + "\nFirst cycle from which every sample has G''(cycle) > 0 in all later "
            "cycles (C + 1: not reached within the run):\n\n"
            + table(["phi", "gamma0", "sign reliable from cycle", "cycles run"], rel))
    return fig, text


def figS_underdamped_trajectory(ctx):
    """Supplement Fig. S1: last two cycles of one particle, underdamped, φ = 0.87,
    γ0 ≈ 0.02, an absorbing sample (the particle with the largest n = 2 mode)."""
    run = ctx.run("underdamped")
    phi = max(p for p, _ in run.job.groups)
    g = _nearest([g for p, g in run.job.groups if p == phi], 0.02)
    idx = run.idx(phi, g, True)
    state = "absorbing" if idx.size else "no absorbing sample: plastic"
    i = int(idx[0] if idx.size else run.idx(phi, g)[0])
    a, b = run.data["fourier/a"][i], run.data["fourier/b"][i]
    p = int(np.argmax(np.linalg.norm(a[1], axis=-1) + np.linalg.norm(b[1], axis=-1)))
    tr = _two_cycles(run, i, p)
    fig, ax = PL._plt().subplots(figsize=(4.4, 4.0), layout="constrained")
    ax.plot(tr[0, :, 0], tr[0, :, 1], "-", color="C1", lw=1.2, label="cycle $n_c-1$")
    ax.plot(tr[1, :, 0], tr[1, :, 1], "o", ms=3, mfc="none", color="C0", label="cycle $n_c$")
    ax.set(xlabel=r"$\tilde x$ [$d_0$]", ylabel=r"$\tilde y$ [$d_0$]",
           title=f"underdamped, $\\gamma_0$={g:g} ({state})")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(fontsize=8)
    gap = float(np.max(np.linalg.norm(tr[1] - tr[0], axis=-1)))
    ext = float(np.ptp(tr[1], axis=0).max())
    return fig, (f"Underdamped, φ = {phi}, γ0 = {g:g}, ω = {run.job.omega:g}, N = {run.job.N}, "
                 f"n_c = {run.job.cycles}; sample {i} ({state}), particle {p}: loop extent "
                 f"{ext:.3g} d0, largest distance between the last two cycles at the same "
                 f"phase {gap:.3g} d0.\n\nPaper (Fig. S1): closed loops, with a region where "
                 "the position depends on n_c (inertia).\n")


def figS_underdamped_fourier(ctx):
    """Supplement Fig. S2: |a⁽ⁿ⁾|, |b⁽ⁿ⁾| against n at φ = 0.87, γ0 ≈ 0.02 and the first
    harmonic against γ0, underdamped, absorbing samples where any."""
    from jamshear.analysis.fourier import magnitudes

    run = ctx.run("underdamped")
    phi = max(p for p, _ in run.job.groups)
    gs = sorted({g for p, g in run.job.groups if p == phi})
    g2 = _nearest(gs, 0.02)

    def pick(g):
        idx = run.idx(phi, g, True)
        return idx if idx.size else run.idx(phi, g)

    idx = pick(g2)
    an = np.asarray(magnitudes(run.data["fourier/a"][idx]))
    bn = np.asarray(magnitudes(run.data["fourier/b"][idx]))
    a1 = np.asarray([mean_se([float(magnitudes(run.data["fourier/a"][i][None])[0])
                              for i in pick(g)]) for g in gs])
    b1 = np.asarray([mean_se([float(magnitudes(run.data["fourier/b"][i][None])[0])
                              for i in pick(g)]) for g in gs])
    K = an.size
    fig = PL.fig5_fourier(np.arange(1, K + 1), {f"$\\gamma_0$={g2:g}": (an, bn)}, gs,
                          a1[:, 0], b1[:, 0], a1[:, 1], b1[:, 1])
    return fig, (f"Underdamped, φ = {phi}, ω = {run.job.omega:g}, N = {run.job.N}.\n\n"
                 + table(["n", "a(n)", "b(n)"], [(n + 1, an[n], bn[n]) for n in range(K)])
                 + "\n" + table(["gamma0", "a(1)/gamma0", "b(1)/gamma0", "samples"],
                                [(g, a1[j, 0] / g, b1[j, 0] / g, int(a1[j, 2]))
                                 for j, g in enumerate(gs)])
                 + "\nPaper (Fig. S2): a⁽¹⁾ the largest, the others non-zero; a⁽¹⁾, b⁽¹⁾ ∝ γ0.\n")
