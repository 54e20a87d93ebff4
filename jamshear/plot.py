"""Figures of the paper (Otsuki & Hayakawa) and its supplement, one function each.

Every function takes plain arrays (numpy or JAX), draws one matplotlib figure and
returns the :class:`matplotlib.figure.Figure`; nothing here runs a simulation or reads a
file (``jamshear.reproduce`` builds the arrays from run files). matplotlib is imported
lazily, with the non-interactive Agg backend unless a backend is already active.

Conventions: strains and moduli in the paper's units (k = d0 = ζ = 1); ``phis`` lists
the packing fractions of the rows of ``(P, G)`` arrays over ``gamma0 (G,)``;
``absorbing`` is the fraction of absorbing samples per point (the paper draws absorbing
points larger than plastic ones); NaN entries are skipped.
"""

from __future__ import annotations

import numpy as np

MARKERS = ("o", "s", "^", "D", "v", "<", ">", "p")


def _plt():
    import matplotlib

    if matplotlib.get_backend().lower() not in ("agg", "module://matplotlib_inline.backend_inline"):
        try:
            matplotlib.use("Agg", force=False)
        except Exception:  # pragma: no cover - an interactive session keeps its backend
            pass
    import matplotlib.pyplot as plt

    return plt


def _fig(ncols=1, nrows=1, size=(5.0, 4.0), **kw):
    plt = _plt()
    fig, ax = plt.subplots(nrows, ncols, figsize=(size[0] * ncols, size[1] * nrows),
                           squeeze=False, layout="constrained", **kw)
    return fig, ax


def _a(x):
    return np.asarray(x, dtype=float)


def _colors(n):
    plt = _plt()
    cmap = plt.get_cmap("viridis")
    return [cmap(v) for v in np.linspace(0.0, 0.85, max(n, 1))]


def _points(ax, x, y, err, absorbing, color, marker, label, open_=False):
    """Absorbing points large, plastic points small (paper Figs. 2, S13)."""
    x, y = _a(x), _a(y)
    err = np.zeros_like(y) if err is None else _a(err)
    ab = np.ones_like(y, bool) if absorbing is None else _a(absorbing) >= 0.5
    for sel, size, lab in ((ab, 7, label), (~ab, 4, None)):
        ok = sel & np.isfinite(y)
        if ok.any():
            ax.errorbar(x[ok], y[ok], yerr=err[ok], fmt=marker, ms=size, color=color,
                        mfc="none" if open_ else color, capsize=2, lw=0.8, label=lab)


def _brackets(ax, brackets, xs, ys, colors, label="$\\gamma_c$ bracket"):
    """Open pentagons at the geometric centre of each yield bracket, with its range."""
    for k, (lo, hi) in enumerate(np.asarray(brackets, float).reshape(-1, 2)):
        if not (np.isfinite(lo) and np.isfinite(hi)):
            continue
        xc = np.sqrt(lo * hi)
        yc = np.interp(np.log(xc), np.log(xs), ys[k]) if np.isfinite(ys[k]).any() else np.nan
        ax.errorbar([xc], [yc], xerr=[[xc - lo], [hi - xc]], fmt="p", ms=10, mfc="none",
                    color=colors[k], capsize=3, label=label if k == 0 else None)


def fig1_trajectories(absorbing, plastic, titles=("(a) absorbing", "(b) plastic")):
    """Paper Fig. 1: non-affine trajectory ``r̃(θ) − r̃(0)`` of one particle over the last
    two cycles. ``absorbing, plastic``: ``(2, T, 2)`` [d0], cycle n_c − 1 then n_c; the
    last cycle is drawn as circles, the one before as a line."""
    fig, ax = _fig(2, size=(4.2, 4.0))
    for a, tr, title in zip(ax[0], (absorbing, plastic), titles):
        tr = _a(tr)
        a.plot(tr[0, :, 0], tr[0, :, 1], "-", color="C1", lw=1.2, label="cycle $n_c-1$")
        a.plot(tr[1, :, 0], tr[1, :, 1], "o", ms=3, mfc="none", color="C0",
               label="cycle $n_c$")
        a.plot(tr[0, 0, 0], tr[0, 0, 1], "k+", ms=10)
        a.set(xlabel=r"$\tilde x$ [$d_0$]", ylabel=r"$\tilde y$ [$d_0$]", title=title)
        a.set_aspect("equal", adjustable="datalim")
        a.legend(fontsize=8)
    return fig


def fig2_storage(gamma0, G, G_err, G_T, absorbing, phis, phi_j, brackets=None):
    """Paper Fig. 2: ``G'`` against γ0 per φ (filled; absorbing large, plastic small),
    the theory ``G'_T`` (Eq. 14, open), yield brackets (open pentagons) and, inset,
    ``G'/√(φ−φ_J)`` against ``γ0/(φ−φ_J)`` in the absorbing state.

    gamma0 ``(G,)``; G, G_err, G_T, absorbing ``(P, G)``; phis ``(P,)``; phi_j scalar or
    ``(P,)``; brackets ``(P, 2)`` or None.
    """
    g = _a(gamma0)
    G, G_T, ab = _a(G), _a(G_T), _a(absorbing)
    dphi = _a(phis) - np.broadcast_to(_a(phi_j), np.shape(phis))
    fig, ax = _fig(size=(6.0, 4.6))
    ax = ax[0, 0]
    cols = _colors(len(phis))
    for k, phi in enumerate(phis):
        m = MARKERS[k % len(MARKERS)]
        _points(ax, g, G[k], None if G_err is None else _a(G_err)[k], ab[k], cols[k], m,
                f"$\\phi$={phi:.3f}")
        ax.plot(g, np.where(ab[k] >= 0.5, G_T[k], np.nan), m, mfc="none", ms=9,
                color=cols[k], label="$G'_T$" if k == 0 else None)
    if brackets is not None:
        _brackets(ax, brackets, g, G, cols)
    ax.set(xscale="log", xlabel=r"$\gamma_0$", ylabel=r"$G'$ [$k$]")
    ax.legend(fontsize=8, loc="lower left")
    ins = ax.inset_axes([0.62, 0.58, 0.36, 0.38])
    for k in range(len(phis)):
        if dphi[k] <= 0:
            continue
        sel = ab[k] >= 0.5
        ins.plot(g[sel] / dphi[k], G[k][sel] / np.sqrt(dphi[k]), MARKERS[k], ms=4,
                 color=cols[k])
        ins.plot(g[sel] / dphi[k], G_T[k][sel] / np.sqrt(dphi[k]), MARKERS[k], ms=6,
                 mfc="none", color=cols[k])
    ins.set_xscale("log")
    import matplotlib.ticker as mticker

    ins.xaxis.set_minor_formatter(mticker.NullFormatter())
    ins.set_xlabel(r"$\gamma_0/(\phi-\phi_J)$", fontsize=7)
    ins.set_ylabel(r"$G'/\sqrt{\phi-\phi_J}$", fontsize=7)
    ins.tick_params(labelsize=6)
    return fig


def fig3_loss(gamma0, Gpp, Gpp_err, Gpp_T, phis, omega, Gpp_omega, Gpp_omega_err,
              lin_omega=None, lin_Gpp=None, aqs=None, gamma0_omega=0.01):
    """Paper Fig. 3: (a) ``G''`` in the absorbing state against γ0 per φ with ``G''_T``
    (Eq. 15, open); (b) ``G''`` against ω at φ = 0.87, γ0 = ``gamma0_omega``, with the
    exact linear response ``G''(ω)`` (∝ ω, Kelvin–Voigt; docs/model.md §10) and, if given, the
    quasi-static (AQS) value ``aqs`` as a horizontal line.

    (a) gamma0 ``(G,)``, Gpp, Gpp_err, Gpp_T ``(P, G)`` (NaN where not absorbing);
    (b) omega, Gpp_omega, Gpp_omega_err ``(W,)``; lin_omega, lin_Gpp ``(M,)``.
    """
    fig, ax = _fig(2, size=(4.8, 4.0))
    a, b = ax[0]
    g = _a(gamma0)
    cols = _colors(len(phis))
    for k, phi in enumerate(phis):
        m = MARKERS[k % len(MARKERS)]
        _points(a, g, _a(Gpp)[k], None if Gpp_err is None else _a(Gpp_err)[k], None,
                cols[k], m, f"$\\phi$={phi:.3f}")
        a.plot(g, _a(Gpp_T)[k], m, mfc="none", ms=9, color=cols[k],
               label="$G''_T$" if k == 0 else None)
    a.set(xscale="log", xlabel=r"$\gamma_0$", ylabel=r"$G''$ [$k$]",
          title="(a) absorbing state")
    a.legend(fontsize=8)
    b.errorbar(_a(omega), _a(Gpp_omega), yerr=_a(Gpp_omega_err), fmt="o", capsize=2,
               label=f"simulation, $\\gamma_0$={gamma0_omega:g}")
    if lin_omega is not None:
        b.plot(_a(lin_omega), _a(lin_Gpp), "k--", lw=1, label="linear response")
    if aqs is not None:
        y = _a(Gpp_omega)
        if np.isfinite(aqs) and aqs > 1e-3 * np.nanmin(np.abs(y)):
            b.axhline(float(aqs), color="C3", ls=":", label="AQS ($\\omega\\to 0$)")
        else:  # ~0 (reversible AQS loop): state it instead of stretching the log axis
            b.plot([], [], " ", label=f"AQS ($\\omega\\to 0$): $G''$={float(aqs):.2g}")
    b.set(xscale="log", yscale="log", xlabel=r"$\omega\tau_0$", ylabel=r"$G''$ [$k$]",
          title=r"(b) $\phi$ = 0.87")
    b.legend(fontsize=8)
    return fig


def fig4_schematic(a1=(1.0, 0.35), b1=(0.25, -0.5), n_points=200):
    """Paper Fig. 4: trajectory shapes from chosen coefficients, ``r̃ − R = a⁽¹⁾ sin θ``
    (a line) and ``a⁽¹⁾ sin θ + b⁽¹⁾ cos θ`` (an ellipse); affine part removed."""
    th = np.linspace(0.0, 2 * np.pi, n_points)
    a1, b1 = _a(a1), _a(b1)
    fig, ax = _fig(2, size=(3.8, 3.8))
    for a, (title, tr) in zip(ax[0], (
            ("(a) only $a^{(1)}$", np.sin(th)[:, None] * a1),
            ("(b) $a^{(1)}$ and $b^{(1)}$", np.sin(th)[:, None] * a1 + np.cos(th)[:, None] * b1))):
        a.plot(tr[:, 0], tr[:, 1], "-", color="C0")
        a.annotate("", xy=a1, xytext=(0, 0), arrowprops=dict(arrowstyle="->", color="C1"))
        a.text(*(a1 * 1.05), "$a^{(1)}$", color="C1")
        if "b^" in title:
            a.annotate("", xy=b1, xytext=(0, 0), arrowprops=dict(arrowstyle="->", color="C2"))
            a.text(*(b1 * 1.1), "$b^{(1)}$", color="C2")
        a.plot(0, 0, "k+")
        lim = 1.3 * max(np.abs(a1).max(), np.abs(b1).max())
        a.set(xlim=(-lim, lim), ylim=(-lim, lim), title=title, xticks=[], yticks=[])
        a.set_aspect("equal")
    return fig


def fig5_fourier(n, magnitudes, gamma0, a1, b1, a1_err=None, b1_err=None):
    """Paper Fig. 5: (a) ``a⁽ⁿ⁾, b⁽ⁿ⁾`` against n, one entry of ``magnitudes`` per
    frequency (``{label: (a (K,), b (K,))}``, first filled, the rest open); (b)
    ``a⁽¹⁾/γ0, b⁽¹⁾/γ0`` against γ0 (arrays ``(G,)``, magnitudes not yet divided)."""
    fig, ax = _fig(2, size=(4.8, 4.0))
    a, b = ax[0]
    n = _a(n)
    for j, (lab, (an, bn)) in enumerate(magnitudes.items()):
        fill = j == 0
        a.plot(n, _a(an), "o-" if fill else "o--", color="C0", mfc="C0" if fill else "none",
               label=f"$a^{{(n)}}$, {lab}")
        a.plot(n, _a(bn), "s-" if fill else "s--", color="C3", mfc="C3" if fill else "none",
               label=f"$b^{{(n)}}$, {lab}")
    a.set(yscale="log", xlabel="$n$", ylabel=r"magnitude [$d_0$]", title="(a)", xticks=n)
    a.legend(fontsize=7)
    g = _a(gamma0)
    b.errorbar(g, _a(a1) / g, yerr=None if a1_err is None else _a(a1_err) / g, fmt="o-",
               label=r"$a^{(1)}/\gamma_0$", capsize=2)
    b.errorbar(g, _a(b1) / g, yerr=None if b1_err is None else _a(b1_err) / g, fmt="s-",
               color="C3", label=r"$b^{(1)}/\gamma_0$", capsize=2)
    b.set(xscale="log", yscale="log", xlabel=r"$\gamma_0$", ylabel=r"[$d_0$]", title="(b)")
    b.legend(fontsize=8)
    return fig


def moduli_vs_cycles(cycles, G, G_err, Gpp, Gpp_err, labels):
    """Supplement Fig. S6: ``G'`` and ``G''`` of cycle n against n (``(C, n_c)`` arrays,
    one row per curve, e.g. per γ0)."""
    fig, ax = _fig(2, size=(4.6, 3.8))
    c = _a(cycles)
    for k, lab in enumerate(labels):
        for a, y, e in ((ax[0, 0], G, G_err), (ax[0, 1], Gpp, Gpp_err)):
            a.errorbar(c, _a(y)[k], yerr=None if e is None else _a(e)[k], fmt="o-", ms=3,
                       capsize=2, label=lab)
    ax[0, 0].set(xlabel="$n_c$", ylabel="$G'$ [$k$]", title="(a)")
    ax[0, 1].set(xlabel="$n_c$", ylabel="$G''$ [$k$]", title="(b)")
    ax[0, 0].legend(fontsize=8)
    return fig


def dr_vs_cycles(cycles, dr, labels, d_c=1e-4):
    """Supplement Fig. S7: ``dr(n_c)`` against ``n_c`` (``dr (C, n_c)``, +inf/NaN skipped)."""
    fig, ax = _fig(size=(5.4, 4.0))
    a = ax[0, 0]
    for k, lab in enumerate(labels):
        y = _a(dr)[k]
        ok = np.isfinite(y) & (y > 0)
        a.plot(_a(cycles)[ok], y[ok], "o-", ms=3, label=lab)
    a.axhline(d_c, color="k", ls=":", lw=1, label="$d_c$")
    a.set(yscale="log", xlabel="$n_c$", ylabel=r"$dr(n_c)$ [$d_0$]")
    a.legend(fontsize=8)
    return fig


def dr_vs_gamma0(gamma0, dr, phis, d_c=1e-4):
    """Supplement Fig. S8: ``dr(n_c)`` (ensemble mean) against γ0 per φ; ``dr (P, G)``."""
    fig, ax = _fig(size=(5.4, 4.0))
    a = ax[0, 0]
    cols = _colors(len(phis))
    for k, phi in enumerate(phis):
        y = np.maximum(_a(dr)[k], 1e-16)
        a.plot(_a(gamma0), y, MARKERS[k % 8] + "-", color=cols[k], label=f"$\\phi$={phi:.3f}")
    a.axhline(d_c, color="k", ls=":", lw=1, label="$d_c$")
    a.set(xscale="log", yscale="log", xlabel=r"$\gamma_0$", ylabel=r"$dr(n_c)$ [$d_0$]")
    a.legend(fontsize=8)
    return fig


def stress_strain(loops, titles=("(a)", "(b)")):
    """Supplement Figs. S9, S10: σ against γ. ``loops``: one list per panel of
    ``(gamma (T,), sigma (T,), label)``."""
    fig, ax = _fig(len(loops), size=(4.4, 3.8))
    for a, panel, title in zip(ax[0], loops, titles):
        for gam, sig, lab in panel:
            a.plot(_a(gam), _a(sig), "-", lw=1, label=lab)
        a.set(xlabel=r"$\gamma$", ylabel=r"$\sigma$ [$k$]", title=title)
        a.legend(fontsize=7)
    return fig


def trajectories_grid(panels, ncols=2):
    """Supplement Figs. S11, S12: last-cycle trajectories ``r' = r̃ − R`` [d0];
    ``panels``: ``{title: (T, 2)}``."""
    items = list(panels.items())
    nrows = int(np.ceil(len(items) / ncols))
    fig, ax = _fig(ncols, nrows, size=(3.8, 3.6))
    for a, (title, tr) in zip(ax.ravel(), items):
        tr = _a(tr)
        a.plot(tr[:, 0], tr[:, 1], "o-", ms=2, lw=0.8)
        a.set(xlabel="$x'$ [$d_0$]", ylabel="$y'$ [$d_0$]", title=title)
        a.ticklabel_format(style="sci", scilimits=(-2, 2))
    for a in ax.ravel()[len(items):]:
        a.set_visible(False)
    return fig


def loss_full(gamma0, Gpp, Gpp_err, absorbing, phis, brackets=None):
    """Supplement Fig. S13: ``G''`` over absorbing and plastic γ0 (``(P, G)`` arrays)."""
    fig, ax = _fig(size=(5.6, 4.2))
    a = ax[0, 0]
    cols = _colors(len(phis))
    for k, phi in enumerate(phis):
        _points(a, gamma0, _a(Gpp)[k], None if Gpp_err is None else _a(Gpp_err)[k],
                _a(absorbing)[k], cols[k], MARKERS[k % 8], f"$\\phi$={phi:.3f}")
    if brackets is not None:
        _brackets(a, brackets, _a(gamma0), _a(Gpp), cols)
    a.set(xscale="log", xlabel=r"$\gamma_0$", ylabel=r"$G''$ [$k$]")
    a.legend(fontsize=8)
    return fig


def kelvin_voigt(omega, G, G_err, Gpp, Gpp_err, lin_omega=None, lin_G=None, lin_Gpp=None,
                 gamma0=1e-7, rest=None):
    """Supplement Fig. S14: ``G'`` and ``G''`` against ω at γ0 → 0, the exact steady
    linear response overlaid (lines), ``G'' ∝ ω`` (dashed) and, if given, the exact
    linear response of the measured cycle started from rest, ``rest = (ω, G', G'')``
    (crosses: what a run of finite n_c must match)."""
    fig, ax = _fig(size=(5.4, 4.2))
    a = ax[0, 0]
    w = _a(omega)
    a.errorbar(w, _a(G), yerr=None if G_err is None else _a(G_err), fmt="o", capsize=2,
               label=f"$G'$, $\\gamma_0$={gamma0:g}")
    a.errorbar(w, _a(Gpp), yerr=None if Gpp_err is None else _a(Gpp_err), fmt="s",
               color="C3", capsize=2, label="$G''$")
    if lin_omega is not None:
        a.plot(_a(lin_omega), _a(lin_G), "-", color="C0", lw=1, label="linear response $G'$")
        a.plot(_a(lin_omega), _a(lin_Gpp), "-", color="C3", lw=1,
               label="linear response $G''$")
    if rest is not None:
        a.plot(_a(rest[0]), _a(rest[1]), "x", color="C0", ms=8, label="linear, from rest")
        a.plot(_a(rest[0]), _a(rest[2]), "x", color="C3", ms=8)
    ok = np.isfinite(_a(Gpp))
    if ok.any():
        j = int(np.argmin(w[ok]))
        a.plot(w, _a(Gpp)[ok][j] * w / w[ok][j], "k--", lw=0.8, label=r"$\propto\omega$")
    a.set(xscale="log", yscale="log", xlabel=r"$\omega\tau_0$", ylabel="[$k$]")
    a.legend(fontsize=7)
    return fig


def reconstruction(true, approx, titles=("(a) $a^{(1)}$", "(b) $a^{(1)}, b^{(1)}$",
                                         "(c) $n\\leq 2$", "(d) $n\\leq 3$")):
    """Supplement Fig. S15: a trajectory ``true (T, 2)`` (line) and its truncated
    Fourier reconstructions ``approx`` (list of ``(T', 2)``, circles)."""
    fig, ax = _fig(2, 2, size=(3.6, 3.4))
    tr = _a(true)
    for a, ap, title in zip(ax.ravel(), approx, titles):
        ap = _a(ap)
        a.plot(tr[:, 0], tr[:, 1], "-", color="C3", lw=1.2)
        a.plot(ap[:, 0], ap[:, 1], "o", ms=2.5, color="C0")
        a.set(title=title, xlabel="$x'$", ylabel="$y'$")
        a.ticklabel_format(style="sci", scilimits=(-2, 2))
    return fig


def ncc(gamma0, n_cc, n_cc_err=None):
    """Supplement Fig. S16: cyclic contact changes ``N_cc`` in the last cycle against
    γ0, with the line ``N_cc ∝ γ0`` through the largest point."""
    fig, ax = _fig(size=(5.0, 4.0))
    a = ax[0, 0]
    g, y = _a(gamma0), _a(n_cc)
    a.errorbar(g, y, yerr=None if n_cc_err is None else _a(n_cc_err), fmt="o", capsize=2,
               label="$N_{cc}$")
    ok = np.isfinite(y) & (y > 0)
    if ok.any():
        j = np.flatnonzero(ok)[-1]
        a.plot(g, y[j] * g / g[j], "k-", lw=0.8, label=r"$\propto\gamma_0$")
    a.set(xscale="log", yscale="log", xlabel=r"$\gamma_0$", ylabel="$N_{cc}$")
    a.legend(fontsize=8)
    return fig


def theory_components(gamma0, storage, loss):
    """Supplement Figs. S17, S18: ``G'_{T,n}`` (``storage = {name: (G,)}``) and
    ``G''_{T,n}`` (``loss``) against γ0, the γ0 → 0 value (first point) as a line."""
    fig, ax = _fig(2, size=(4.8, 4.0))
    g = _a(gamma0)
    for a, comps, ylab in ((ax[0, 0], storage, "$G'_{T,n}$ [$k$]"),
                           (ax[0, 1], loss, "$G''_{T,n}$ [$k$]")):
        for j, (name, y) in enumerate(comps.items()):
            y = _a(y)
            a.plot(g, y, MARKERS[j % 8], color=f"C{j}", label=name)
            ok = np.isfinite(y)
            if ok.any():
                a.axhline(y[ok][0], color=f"C{j}", lw=0.6, ls="--")
        a.set(xscale="log", xlabel=r"$\gamma_0$", ylabel=ylab)
        a.legend(fontsize=8)
    return fig


def harmonics(gamma0, G_n, Gpp_n, orders=(1, 2, 3)):
    """Supplement Figs. S19, S20: ``|G'_n|`` and ``|G''_n|`` against γ0 (``(K, G)``)."""
    fig, ax = _fig(2, size=(4.8, 4.0))
    g = _a(gamma0)
    for a, arr, ylab in ((ax[0, 0], G_n, "$|G'_n|$ [$k$]"), (ax[0, 1], Gpp_n, "$|G''_n|$ [$k$]")):
        for j, n in enumerate(orders):
            a.plot(g, np.abs(_a(arr)[j]), MARKERS[j] + "-", label=f"$n$={n}")
        a.set(xscale="log", yscale="log", xlabel=r"$\gamma_0$", ylabel=ylab)
        a.legend(fontsize=8)
    return fig


def underdamped(gamma0, G, G_T, Gpp, Gpp_T, absorbing, phis, phi_j):
    """Supplement Figs. S3, S4 (underdamped SLLOD): (a) ``G'/√(φ−φ_J)`` against
    ``γ0/(φ−φ_J)`` with ``G'_T``; (b) ``G''`` with ``G''_T`` against γ0, absorbing only."""
    fig, ax = _fig(2, size=(4.8, 4.0))
    a, b = ax[0]
    g = _a(gamma0)
    dphi = _a(phis) - np.broadcast_to(_a(phi_j), np.shape(phis))
    cols = _colors(len(phis))
    for k, phi in enumerate(phis):
        sel = _a(absorbing)[k] >= 0.5
        m = MARKERS[k % 8]
        if dphi[k] > 0:
            s = np.sqrt(dphi[k])
            a.plot(g[sel] / dphi[k], _a(G)[k][sel] / s, m, color=cols[k],
                   label=f"$\\phi$={phi:.3f}")
            a.plot(g[sel] / dphi[k], _a(G_T)[k][sel] / s, m, mfc="none", ms=9, color=cols[k])
        b.plot(g[sel], _a(Gpp)[k][sel], m, color=cols[k], label=f"$\\phi$={phi:.3f}")
        b.plot(g[sel], _a(Gpp_T)[k][sel], m, mfc="none", ms=9, color=cols[k])
    a.set(xscale="log", xlabel=r"$\gamma_0/(\phi-\phi_J)$", ylabel=r"$G'/\sqrt{\phi-\phi_J}$",
          title="(a) underdamped")
    b.set(xscale="log", xlabel=r"$\gamma_0$", ylabel="$G''$ [$k$]", title="(b) underdamped")
    a.legend(fontsize=8)
    return fig


# ---------------------------------------------------------------- from a run result
# The functions below take a jamshear.RunResult (jamshear.run, jamshear.run_aqs or
# jamshear.read_run) and draw it; `jamshear plot RUN.h5 --kind …` calls the same ones.

KINDS = ("moduli", "trajectory", "lissajous", "dr")


def _groups(result):
    """``[(label, sample indices)]`` of the (φ, γ0) groups of a result."""
    keys = sorted({(round(float(p), 6), float(g)) for p, g in zip(result.phi, result.gamma0)})
    out = []
    for p, g in keys:
        sel = np.nonzero(np.isclose(result.phi, p) & (result.gamma0 == g))[0]
        out.append((f"$\\phi$={p:.4g}, $\\gamma_0$={g:.3g}", sel))
    return out


def _mean_se(x):
    x = _a(x)
    n = x.shape[0]
    return x.mean(0), (x.std(0, ddof=1) / np.sqrt(n) if n > 1 else np.zeros(x.shape[1:]))


def moduli(result):
    """(a) G' and G'' of the last cycle against γ0, group means ± SE over the samples
    (absorbing fraction ≥ ½ large markers); (b) G' and G'' of every cycle against the
    cycle number, one curve per (φ, γ0) group. Moduli in k."""
    fig, ax = _fig(2, size=(4.8, 3.8))
    groups = _groups(result)
    cols = _colors(len(groups))
    ab = result.absorbing if result.absorbing is not None else np.ones(result.n_samples, bool)
    g0 = np.array([float(result.gamma0[s[0]]) for _, s in groups])
    for j, (name, marker) in enumerate((("G_storage", "o"), ("G_loss", "s"))):
        vals = getattr(result, name)
        m = np.array([_mean_se(vals[s][:, None])[0][0] for _, s in groups])
        e = np.array([_mean_se(vals[s][:, None])[1][0] for _, s in groups])
        f = np.array([np.mean(ab[s]) for _, s in groups])
        _points(ax[0, 0], g0, m, e, f, f"C{j}", marker, ("$G'$", "$G''$")[j])
    ax[0, 0].set(xscale="log" if np.all(g0 > 0) and len(g0) > 1 else "linear",
                 xlabel=r"$\gamma_0$", ylabel="modulus [$k$]", title="(a) last cycle")
    ax[0, 0].legend(fontsize=8)
    if result.G_storage_cycle is not None:
        c = np.arange(1, result.G_storage_cycle.shape[1] + 1)
        for k, (lab, s) in enumerate(groups):
            for y, ls in ((result.G_storage_cycle, "o-"), (result.G_loss_cycle, "s--")):
                mm, ee = _mean_se(y[s])
                ax[0, 1].errorbar(c, mm, yerr=ee, fmt=ls, ms=3, capsize=2, color=cols[k],
                                  label=lab if ls == "o-" else None)
        ax[0, 1].set(xlabel="cycle $n$", ylabel="$G'$ (o), $G''$ (s) [$k$]",
                     title="(b) every cycle")
        ax[0, 1].xaxis.set_major_locator(_plt().MaxNLocator(integer=True))
        ax[0, 1].legend(fontsize=7)
    return fig


def trajectory(result, sample: int = 0, particle: int | None = None):
    """The non-affine trajectory r̃(θ) − r̃(0) of one particle over the recorded cycles
    (paper Fig. 1); ``particle`` defaults to the one with the largest |a⁽¹⁾|. Lengths
    in d0."""
    if result.trajectory_positions is None or result.trajectory_positions.shape[1] == 0:
        raise ValueError("the result has no recorded trajectory (record_cycles = 0)")
    if particle is None:
        particle = int(np.argmax(np.linalg.norm(result.fourier_a[sample, 0], axis=-1)))
    tr = _a(result.trajectory_positions[sample, :, particle])
    tr = tr - tr[0]
    rc = int(result.attrs.get("record_cycles", 1)) or 1
    fig, ax = _fig(size=(4.6, 4.2))
    a = ax[0, 0]
    for c, part in enumerate(np.array_split(tr, rc)):
        a.plot(part[:, 0], part[:, 1], "-", lw=1.2, label=f"recorded cycle {c + 1}")
    a.plot([0], [0], "ko", ms=4)
    a.set(xlabel=r"$\tilde x - \tilde x(0)$ [$d_0$]", ylabel=r"$\tilde y - \tilde y(0)$ [$d_0$]",
          title=f"sample {sample} ($\\gamma_0$={float(result.gamma0[sample]):.3g}), "
                f"particle {particle}")
    a.set_aspect("equal", adjustable="datalim")
    a.ticklabel_format(style="sci", scilimits=(-2, 3))
    a.xaxis.set_major_locator(_plt().MaxNLocator(5))
    a.legend(fontsize=8)
    return fig


def lissajous(result, samples=None):
    """Stress–strain loops over the recorded phases (elastic Lissajous curves), scaled by
    the amplitude so that loops of different γ0 compare: (σ − ⟨σ⟩)/γ0 [k] against
    γ/γ0 = sin θ, ⟨σ⟩ the mean over the recorded phases (the residual stress of the
    packing); the slope through the loop is G', its width G''. One per sample (default: the
    first of each (φ, γ0) group)."""
    if result.trajectory_sigma is None or result.trajectory_sigma.shape[1] == 0:
        raise ValueError("the result has no recorded stress (record_cycles = 0)")
    if samples is None:
        samples = [int(s[0]) for _, s in _groups(result)]
    th = _a(result.trajectory_theta)
    fig, ax = _fig(size=(5.0, 4.0))
    a = ax[0, 0]
    cols = _colors(len(samples))
    for k, s in enumerate(samples):
        g = float(result.gamma0[s])
        sig = _a(result.trajectory_sigma[s])
        a.plot(np.sin(th), (sig - sig.mean()) / g, "-", color=cols[k], lw=1.2,
               label=f"sample {s}, $\\gamma_0$={g:.3g}")
    a.set(xlabel=r"$\gamma / \gamma_0 = \sin\theta$",
          ylabel=r"$(\sigma - \langle\sigma\rangle) / \gamma_0$ [$k$]",
          title="stress–strain loops, recorded cycles")
    a.axhline(0, color="0.7", lw=0.5)
    a.legend(fontsize=8)
    return fig


def dr(result):
    """dr(n) = min_m dr_m(n) against the cycle n for every sample, with the absorbing
    threshold d_c (lengths in d0)."""
    if result.dr is None:
        raise ValueError("the result has no dr (a file without states)")
    labels = [f"sample {s}, $\\gamma_0$={float(g):.3g}" for s, g in enumerate(result.gamma0)]
    c = np.arange(1, result.dr.shape[1] + 1)
    fig = dr_vs_cycles(c, result.dr, labels, float(result.attrs.get("d_c", 1e-4)))
    fig.axes[0].xaxis.set_major_locator(_plt().MaxNLocator(integer=True))
    return fig


def draw(result, kind: str = "moduli", **kw):
    """The figure of ``kind`` (one of :data:`KINDS`) for a run result."""
    if kind not in KINDS:
        from jamshear.checks import ParameterError

        raise ParameterError(f"kind={kind!r} is not one of {list(KINDS)}")
    return {"moduli": moduli, "trajectory": trajectory, "lissajous": lissajous,
            "dr": dr}[kind](result, **kw)
