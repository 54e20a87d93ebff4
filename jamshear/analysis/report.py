"""The paper's analysis of whole runs: :func:`analyze` (what ``jamshear analyze`` prints).

For each sample of each run (docs/analysis.md): the first-order theory G'_T, G''_T and
their terms (paper Eqs. 14, 15) from the Fourier coefficients R, a⁽¹⁾, b⁽¹⁾; the
higher-harmonics ratio; the state (dr, period, absorbing with threshold d_c); the
Fourier magnitudes; the LAOS Chebyshev coefficients; the split of G'_T, G''_T and of the
simulated G', G'' into pairs whose contact changed in the last cycle and the others; the
moduli of the loop rebuilt from its first modes. Then, merged over all runs, one row per
(φ, γ0, ω) with ensemble means and standard errors (the absorbing fraction with its
binomial error), and the yield bracket of γ0 per (φ, ω).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from jamshear import pairs as pairs_mod
from jamshear import schema
from jamshear.analysis import fourier, laos, moduli, states, theory
from jamshear.checks import check_range

MEAN_COLUMNS = ("G_storage", "G_loss", "G_T", "Gpp_T", "hh_ratio", "N_cc")

# (column, header, units, meaning) of the printed table, in order
LEGEND = (
    ("phi", "phi", "1", "packing fraction"),
    ("gamma0", "gamma0", "1", "strain amplitude"),
    ("omega", "omega", "1/tau0", "angular frequency"),
    ("samples", "S", "1", "samples in the group"),
    ("G_storage", "G'", "k", "storage modulus G'_1 of the last cycle (Eq. 4), mean ± SE"),
    ("G_loss", "G''", "k", "loss modulus G''_1 of the last cycle (Eq. 5), mean ± SE"),
    ("G_T", "G'_T", "k", "first-order theory G'_T (Eq. 14), mean ± SE"),
    ("Gpp_T", "G''_T", "k", "first-order theory G''_T (Eq. 15), mean ± SE"),
    ("hh_ratio", "hh", "1", "higher harmonics √(Σ_{n≥2} G'_n²+G''_n²)/√(G'_1²+G''_1²), mean ± SE"),
    ("fraction_absorbing", "absorbing", "1",
     "fraction of samples with dr < d_c (absorbing state) ± binomial SE"),
    ("N_cc", "N_cc", "1", "contact changes Σ_pairs ⌊t_p/2⌋ in the last cycle, mean ± SE"),
)


class Analysis(NamedTuple):
    """Result of :func:`analyze`.

    samples: one dict per input run, ``{name: array}`` with the names, shapes and units
      of jamshear/schema.py ``ANALYSIS`` (``G_T`` (S,) [k], ``absorbing`` (S,), …).
    groups: one dict per (φ, γ0, ω) over all runs: ``phi, gamma0, omega, samples,
      absorbing`` (count), ``fraction_absorbing`` and ``fraction_absorbing_se``
      (binomial), and ``X``, ``X_se`` for X in :data:`MEAN_COLUMNS` (moduli [k]).
    yields: one dict per (φ, ω) with ≥ 2 amplitudes: ``gamma_c_lo``, ``gamma_c_hi``
      (``None`` where the sweep does not bound γ_c on that side) and ``text``.
    d_c: the absorbing threshold used for each run [d0].
    """

    samples: tuple
    groups: list
    yields: list
    d_c: tuple

    def table(self) -> str:
        """The text table ``jamshear analyze`` prints, with units and a legend."""
        return format_table(self.groups, self.yields)

    def to_pandas(self):
        """The groups as a data frame (needs pandas: ``pip install 'jamshear[frames]'``)."""
        from jamshear.result import _optional

        return _optional("pandas").DataFrame(self.groups)


def analyze(results, *, d_c: float | None = None, absorbing_only: bool = False) -> Analysis:
    """Analyse one run or several (a :class:`~jamshear.RunResult`, a run-file path, or a
    list of them); see the module docstring.

    Args:
      d_c: absorbing threshold [d0] (default: each run's ``d_c`` attribute, else 1e-4).
      absorbing_only: average the group means only over absorbing samples (where the
        first-order theory applies); the absorbing fraction always counts all samples.
    """
    from jamshear.result import RunResult, read_run

    if isinstance(results, (RunResult, str)) or hasattr(results, "__fspath__"):
        results = [results]
    results = [r if isinstance(r, RunResult) else read_run(r) for r in results]
    per, used = [], []
    for r in results:
        dc = check_range("d_c", d_c if d_c is not None else r.attrs.get("d_c", states.D_C),
                         0.0, None, lo_open=True)
        per.append(analyze_samples(r, dc))
        used.append(float(dc))
    groups = group_rows(results, per, absorbing_only)
    return Analysis(tuple(per), groups, yield_rows(groups), tuple(used))


def _toggle_weights(r, pairs):
    """Per centre-pair 0/1 weight: the contact of the pair changed in the last cycle."""
    n = r.n_particles
    pi, pj, tog = r.pair_i, r.pair_j, r.contact_toggles
    out = np.zeros(np.shape(pairs.i), float)
    ci, cj, cm = (np.asarray(x) for x in (pairs.i, pairs.j, pairs.mask))
    for s in range(out.shape[0]):
        changed = {int(k) for k in (pi[s].astype(np.int64) * n + pj[s])[tog[s] > 0]}
        keys = ci[s].astype(np.int64) * n + cj[s]
        out[s] = [1.0 if (m and int(k) in changed) else 0.0 for k, m in zip(keys, cm[s])]
    return out


def analyze_samples(r, d_c: float) -> dict[str, np.ndarray]:
    """Per-sample analysis of one :class:`~jamshear.RunResult` → ``{ANALYSIS name: array}``."""
    k = float(r.attrs.get("k", 1.0))
    g0 = np.asarray(r.gamma0, float)
    R, a, b = (jnp.asarray(x) for x in (r.fourier_R, r.fourier_a, r.fourier_b))
    dia, L = jnp.asarray(r.diameters), jnp.asarray(r.box_size, float)
    pairs = theory.centre_pairs(R, dia, L)
    t = theory.theory_moduli(R, a[:, 0], b[:, 0], dia, L, jnp.asarray(g0), k, pairs)
    dr_m = states.displacements(jnp.asarray(r.strobe_positions), int(r.attrs.get("m_max", 4)))
    dr, period, absorbing = states.state(dr_m, d_c)
    gs, gl = r.G_storage_n, r.G_loss_n
    cheb = laos.chebyshev(gs, gl, float(r.attrs["omega"]))
    out = {f: np.asarray(v) for f, v in t._asdict().items() if f != "overflow"}
    out.update({
        "higher_harmonic_ratio": np.asarray(moduli.higher_harmonic_ratio(gs, gl)),
        "dr": np.asarray(dr), "period": np.asarray(period), "absorbing": np.asarray(absorbing),
        "a_magnitude": np.stack([np.asarray(fourier.magnitudes(x)) for x in a]),
        "b_magnitude": np.stack([np.asarray(fourier.magnitudes(x)) for x in b]),
        "laos_n": np.asarray(cheb.n), "laos_e": np.asarray(cheb.e), "laos_v": np.asarray(cheb.v),
    })
    if all(x is not None for x in (r.contact_toggles, r.pair_i, r.pair_j)):
        w = _toggle_weights(r, pairs)
        for name, wt in (("changing", w), ("persistent", 1.0 - w)):
            tt = theory.theory_moduli(R, a[:, 0], b[:, 0], dia, L, jnp.asarray(g0), k, pairs,
                                      pair_weights=jnp.asarray(wt) * np.asarray(pairs.mask))
            out[f"{name}/G_T"] = np.asarray(tt.G_T)
            out[f"{name}/Gpp_T"] = np.asarray(tt.Gpp_T)
    # beyond the paper: the exact stress along the loop rebuilt from its first n modes
    K = a.shape[1]
    modes = sorted({m for m in (1, 2, 3, K) if m <= K})
    skin = 0.3 + float(np.max(g0)) + 2.0 * float(jnp.max(jnp.sum(jnp.abs(a) + jnp.abs(b), 1)))
    r_list = float(np.max(np.asarray(dia))) + skin
    cap = pairs_mod.suggest_capacity(pairs_mod.count_candidates(R / L[:, None, None], L, 0.0,
                                                                r_list))
    loop_pairs = pairs_mod.build(R / L[:, None, None], dia, L, jnp.zeros_like(L), r_list, cap)
    rec = [theory.reconstructed_moduli(R, a, b, L, jnp.asarray(g0), loop_pairs, m, K=1)
           for m in modes]
    out["reconstructed/n_modes"] = np.array(modes)
    out["reconstructed/G_storage"] = np.stack([np.asarray(x[0][:, 0]) for x in rec], -1)
    out["reconstructed/G_loss"] = np.stack([np.asarray(x[1][:, 0]) for x in rec], -1)
    if all(x is not None for x in (r.contact_toggles, r.pair_G_storage, r.pair_G_loss)):
        # the simulation's own G', G'' split over the same two classes of pairs
        changed = r.contact_toggles > 0
        for name, sel in (("changing", changed), ("persistent", ~changed)):
            out[f"{name}/G_storage"] = np.sum(r.pair_G_storage * sel, axis=-1)
            out[f"{name}/G_loss"] = np.sum(r.pair_G_loss * sel, axis=-1)
    known = schema.by_name("analysis")
    assert set(out) <= set(known), sorted(set(out) - set(known))  # the schema lists them all
    return out


def group_rows(results, per, absorbing_only=False) -> list[dict]:
    """Merge samples of all runs by (φ, γ0, ω); ensemble mean ± SE per column."""
    buckets: dict = {}
    for r, o in zip(results, per):
        w = r.omega
        for s in range(r.n_samples):
            key = (round(float(r.phi[s]), 6), float(f"{float(r.gamma0[s]):.10g}"),
                   float(f"{w:.10g}"))
            rec = {"G_storage": r.G_storage[s], "G_loss": r.G_loss[s],
                   "G_T": o["G_T"][s], "Gpp_T": o["Gpp_T"][s],
                   "hh_ratio": o["higher_harmonic_ratio"][s],
                   "absorbing": bool(o["absorbing"][s]), "N_cc": float(r.N_cc[s])}
            buckets.setdefault(key, []).append(rec)
    rows = []
    for (phi, g0, w), recs in sorted(buckets.items()):
        n = len(recs)
        n_abs = sum(rec["absorbing"] for rec in recs)
        p = n_abs / n
        use = [rec for rec in recs if rec["absorbing"]] if absorbing_only else recs
        row = {"phi": phi, "gamma0": g0, "omega": w, "samples": n, "absorbing": int(n_abs),
               "fraction_absorbing": p,
               # binomial standard error sqrt(p(1−p)/(n−1)) (n = 1: 0)
               "fraction_absorbing_se": math.sqrt(p * (1 - p) / max(n - 1, 1))}
        for col in MEAN_COLUMNS:
            if use:
                m, se = moduli.ensemble_mean(np.array([rec[col] for rec in use], float))
                row[col], row[col + "_se"] = float(m), float(se)
            else:
                row[col], row[col + "_se"] = float("nan"), float("nan")
        rows.append(row)
    return rows


def yield_rows(rows) -> list[dict]:
    """γ_c bracket per (φ, ω) from the absorbing fraction against γ0 (threshold ½);
    a side the sweep does not bound is ``None``; ``text`` says it in words."""
    out = []
    for phi, w in sorted({(r["phi"], r["omega"]) for r in rows}):
        sel = [r for r in rows if r["phi"] == phi and r["omega"] == w]
        if len(sel) < 2:
            continue
        g = np.array([r["gamma0"] for r in sel])
        lo, hi = (float(x) for x in states.yield_bracket(
            g, np.array([r["fraction_absorbing"] for r in sel])))
        lo = None if math.isnan(lo) else lo
        hi = None if math.isnan(hi) else hi
        if lo is not None and hi is not None:
            text = f"{lo:.3g} < gamma_c < {hi:.3g}"
        elif hi is not None:
            text = f"gamma_c < {hi:.3g} (already the smallest gamma0 is mostly not absorbing)"
        elif lo is not None:
            text = f"gamma_c > {lo:.3g} (the largest gamma0 is still mostly absorbing)"
        else:
            text = "none (the absorbing fraction never crosses 1/2 from above)"
        out.append({"phi": phi, "omega": w, "gamma_c_lo": lo, "gamma_c_hi": hi, "text": text})
    return out


def _pm(r, col):
    """``mean±SE`` with the SE to two significant digits and the mean to the same decimal
    place (4 significant digits when the SE is 0, one sample); ``n/a`` without samples."""
    m, se = r[col], r[col + "_se"]
    if not math.isfinite(m):
        return "n/a"
    if not (math.isfinite(se) and se > 0):
        return f"{m:.4g}±0"
    d = 1 - math.floor(math.log10(se))
    if d > 8 or abs(m) >= 1e6:
        return f"{m:.3e}±{se:.1e}"
    d = max(d, 0)
    return f"{m:.{d}f}±{se:.{d}f}"


def format_table(rows, yields) -> str:
    """Fixed-width table: a header, a units line, one row per group (each ``mean±SE``
    rounded to the precision of its standard error), the yield lines and a legend."""
    w = {"phi": 7, "gamma0": 9, "omega": 8, "samples": 3, "fraction_absorbing": 11}
    width = 17
    head = [f"{h:>{w.get(c, width)}}" for c, h, _, _ in LEGEND]
    units = [f"{'[' + u + ']':>{w.get(c, width)}}" for c, _, u, _ in LEGEND]
    lines = [" ".join(head), " ".join(units)]
    for r in rows:
        cells = [f"{r['phi']:>7.4f}", f"{r['gamma0']:>9.3g}", f"{r['omega']:>8.3g}",
                 f"{r['samples']:>3d}"]
        for c in ("G_storage", "G_loss", "G_T", "Gpp_T", "hh_ratio"):
            cells.append(f"{_pm(r, c):>{width}}")
        cells.append(f"{r['fraction_absorbing']:.2f}±{r['fraction_absorbing_se']:.2f}"
                     .rjust(w["fraction_absorbing"]))
        cells.append(f"{_pm(r, 'N_cc'):>{width}}")
        lines.append(" ".join(cells))
    for y in yields:
        lines.append(f"yield (phi={y['phi']:.4f}, omega={y['omega']:.3g}): {y['text']}")
    lines.append("legend: (± is one standard error over the samples of the group; units: "
                 "k spring constant, d0 large-disk diameter, tau0 = zeta/k)")
    lines.extend(f"  {h:<10} [{u}] {m}" for _, h, u, m in LEGEND[3:])
    return "\n".join(lines)


def write_analysis(path, analysis: Analysis, index: int = 0, source=None) -> None:
    """Write the per-sample analysis of run ``index`` as a ``kind="analysis"`` file
    (datasets and units: jamshear/schema.py ``ANALYSIS``)."""
    from jamshear.io import write_h5

    attrs = {"d_c": analysis.d_c[index]}
    if source is not None:
        attrs["source"] = str(source)
    write_h5(path, analysis.samples[index], attrs, kind="analysis",
             units=schema.units("analysis"))


def write_in_place(path, analysis: Analysis, index: int = 0) -> None:
    """Replace the ``analysis/`` group of run file ``path`` atomically (copy, modify,
    rename); units from jamshear/schema.py ``ANALYSIS``."""
    import shutil

    import h5py

    from jamshear import __version__
    from jamshear.io import atomic_path

    units = schema.units("analysis")
    with atomic_path(path) as tmp:
        shutil.copyfile(path, tmp)
        with h5py.File(tmp, "a") as f:
            if "analysis" in f:
                del f["analysis"]
            grp = f.create_group("analysis")
            grp.attrs["jamshear_version"] = __version__
            grp.attrs["d_c"] = analysis.d_c[index]
            for name, arr in analysis.samples[index].items():
                ds = grp.create_dataset(name, data=arr)
                ds.attrs["units"] = units[name]
