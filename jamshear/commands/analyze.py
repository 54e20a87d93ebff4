"""``jamshear analyze``: moduli, theory G'_T/G''_T, states and N_cc of run files.

Reads run files (issue 3 schema, docs/file-format.md), evaluates the paper's first-order
theory from the stored Fourier coefficients, recomputes the states, writes the per-sample
results back under ``analysis/`` (docs/analysis.md; atomically: copy, modify, rename) and
prints one row per (φ, γ0, ω) group merged over all files given, with standard errors.
"""

from __future__ import annotations

import argparse

COLUMNS = ("phi", "gamma0", "omega", "samples", "G_storage", "G_loss", "G_T", "Gpp_T",
           "hh_ratio", "fraction_absorbing", "N_cc")


def register(sub) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "analyze",
        help="G', G'', theory G'_T/G''_T, states, N_cc of run files (table, JSON, CSV)",
        description="Analyse run files from `jamshear run`: per sample the first-order "
        "theory G'_T, G''_T (paper Eqs. 14, 15) from fourier/R, a, b, the higher-harmonics "
        "ratio, the state with threshold d_c, the Fourier magnitudes and the LAOS "
        "coefficients are written back to each file under analysis/ (docs/analysis.md); "
        "ensemble means ± standard errors are printed per (phi, gamma0, omega) group, "
        "merged over all files, and the yield bracket of gamma0 per (phi, omega).",
    )
    p.add_argument("runs", nargs="+", help="run files (HDF5, kind=run)")
    out = p.add_mutually_exclusive_group()
    out.add_argument("--json", action="store_true", help="print JSON (groups and yield brackets)")
    out.add_argument("--csv", action="store_true", help="print CSV, one row per group")
    p.add_argument("--d-c", type=float, default=None,
                   help="absorbing threshold d_c in d0 (default: the file's d_c, else 1e-4)")
    p.add_argument("--absorbing-only", action="store_true",
                   help="average only over absorbing samples (where the theory applies)")
    p.add_argument("--no-write", action="store_true",
                   help="do not write analysis/ datasets back into the run files")
    p.set_defaults(func=run)
    return p


REQUIRED = ("G_storage", "G_loss", "G_storage_n", "G_loss_n", "strobe_positions",
            "fourier/R", "fourier/a", "fourier/b", "N_cc", "diameters", "box_size", "phi",
            "gamma0")


def _load(path):
    import numpy as np

    from jamshear.io import FileFormatError, open_h5, read_attrs

    with open_h5(path, kind="run") as f:
        missing = [name for name in REQUIRED if name not in f]
        if missing:
            raise FileFormatError(f"{str(path)!r} lacks datasets {missing} of a run file")
        data = {name: np.asarray(f[name][()]) for name in REQUIRED}
        for name in ("contact_toggles", "pair_i", "pair_j", "pair_G_storage", "pair_G_loss"):
            if name in f:
                data[name] = np.asarray(f[name][()])
        attrs = read_attrs(f)
    if "omega" not in attrs:
        raise FileFormatError(f"{str(path)!r} has no attribute omega")
    return data, attrs


def _toggle_weights(data, pairs):
    """Per centre-pair 0/1 weight: the contact of the pair changed in the last cycle."""
    import numpy as np

    n = data["diameters"].shape[-1]
    pi, pj, tog = data["pair_i"], data["pair_j"], data["contact_toggles"]
    out = np.zeros(np.shape(pairs.i), float)
    ci, cj, cm = (np.asarray(x) for x in (pairs.i, pairs.j, pairs.mask))
    for s in range(out.shape[0]):
        changed = {int(k) for k in (pi[s].astype(np.int64) * n + pj[s])[tog[s] > 0]}
        keys = ci[s].astype(np.int64) * n + cj[s]
        out[s] = [1.0 if (m and int(k) in changed) else 0.0 for k, m in zip(keys, cm[s])]
    return out


def analyze_file(path, d_c=None) -> dict:
    """Per-sample analysis of one run file → dict of ``analysis/...`` arrays and attrs."""
    import jax.numpy as jnp
    import numpy as np

    from jamshear.analysis import fourier, laos, moduli, states, theory
    from jamshear.checks import check_range

    data, attrs = _load(path)
    d_c = check_range("--d-c", d_c if d_c is not None else attrs.get("d_c", states.D_C),
                      0.0, None, lo_open=True)
    k = float(attrs.get("k", 1.0))
    g0 = data["gamma0"].astype(float)
    R, a, b = (jnp.asarray(data[f"fourier/{x}"]) for x in "Rab")
    dia, L = jnp.asarray(data["diameters"]), jnp.asarray(data["box_size"], float)
    pairs = theory.centre_pairs(R, dia, L)
    t = theory.theory_moduli(R, a[:, 0], b[:, 0], dia, L, jnp.asarray(g0), k, pairs)
    dr_m = states.displacements(jnp.asarray(data["strobe_positions"]), int(attrs.get("m_max", 4)))
    dr, period, absorbing = states.state(dr_m, d_c)
    gs, gl = data["G_storage_n"], data["G_loss_n"]
    cheb = laos.chebyshev(gs, gl, float(attrs["omega"]))
    out = {f"analysis/{f}": np.asarray(v) for f, v in t._asdict().items() if f != "overflow"}
    out.update({
        "analysis/higher_harmonic_ratio": np.asarray(moduli.higher_harmonic_ratio(gs, gl)),
        "analysis/dr": np.asarray(dr), "analysis/period": np.asarray(period),
        "analysis/absorbing": np.asarray(absorbing),
        "analysis/a_magnitude": np.stack([np.asarray(fourier.magnitudes(x)) for x in a]),
        "analysis/b_magnitude": np.stack([np.asarray(fourier.magnitudes(x)) for x in b]),
        "analysis/laos_n": np.asarray(cheb.n), "analysis/laos_e": np.asarray(cheb.e),
        "analysis/laos_v": np.asarray(cheb.v),
    })
    if all(x in data for x in ("contact_toggles", "pair_i", "pair_j")):
        w = _toggle_weights(data, pairs)
        for name, wt in (("changing", w), ("persistent", 1.0 - w)):
            tt = theory.theory_moduli(R, a[:, 0], b[:, 0], dia, L, jnp.asarray(g0), k, pairs,
                                      pair_weights=jnp.asarray(wt) * np.asarray(pairs.mask))
            out[f"analysis/{name}/G_T"] = np.asarray(tt.G_T)
            out[f"analysis/{name}/Gpp_T"] = np.asarray(tt.Gpp_T)
    # beyond the paper: the exact stress along the loop rebuilt from its first n modes
    from jamshear import pairs as pairs_mod

    K = a.shape[1]
    modes = [m for m in (1, 2, 3, K) if m <= K]
    modes = sorted(set(modes))
    skin = 0.3 + float(np.max(g0)) + 2.0 * float(jnp.max(jnp.sum(jnp.abs(a) + jnp.abs(b), 1)))
    r_list = float(np.max(np.asarray(dia))) + skin
    cap = pairs_mod.suggest_capacity(pairs_mod.count_candidates(R / L[:, None, None], L, 0.0,
                                                                r_list))
    loop_pairs = pairs_mod.build(R / L[:, None, None], dia, L, jnp.zeros_like(L), r_list, cap)
    rec = [theory.reconstructed_moduli(R, a, b, L, jnp.asarray(g0), loop_pairs, m, K=1)
           for m in modes]
    out["analysis/reconstructed/n_modes"] = np.array(modes)
    out["analysis/reconstructed/G_storage"] = np.stack([np.asarray(x[0][:, 0]) for x in rec], -1)
    out["analysis/reconstructed/G_loss"] = np.stack([np.asarray(x[1][:, 0]) for x in rec], -1)
    if all(x in data for x in ("contact_toggles", "pair_G_storage", "pair_G_loss")):
        # the simulation's own G', G'' split over the same two classes of pairs
        changed = data["contact_toggles"] > 0
        for name, sel in (("changing", changed), ("persistent", ~changed)):
            out[f"analysis/{name}/G_storage"] = np.sum(data["pair_G_storage"] * sel, axis=-1)
            out[f"analysis/{name}/G_loss"] = np.sum(data["pair_G_loss"] * sel, axis=-1)
    return {"path": str(path), "data": data, "attrs": attrs, "out": out, "d_c": d_c}


def write_back(path, out: dict, meta: dict) -> None:
    """Replace the ``analysis/`` group of ``path`` atomically (copy, modify, rename)."""
    import shutil

    import h5py

    from jamshear import __version__
    from jamshear.io import atomic_path

    with atomic_path(path) as tmp:
        shutil.copyfile(path, tmp)
        with h5py.File(tmp, "a") as f:
            if "analysis" in f:
                del f["analysis"]
            grp = f.create_group("analysis")
            grp.attrs["jamshear_version"] = __version__
            for key, val in meta.items():
                grp.attrs[key] = val
            for name, arr in out.items():
                ds = f.create_dataset(name, data=arr)
                if "/G" in name:
                    ds.attrs["units"] = "k"
                elif name.endswith(("magnitude", "/dr")):
                    ds.attrs["units"] = "d0"


def group_rows(results, absorbing_only=False):
    """Merge samples of all files by (φ, γ0, ω); ensemble mean ± SE per column."""
    import numpy as np

    from jamshear.analysis import moduli

    buckets: dict = {}
    for res in results:
        d, o = res["data"], res["out"]
        w = float(res["attrs"]["omega"])
        for s in range(d["gamma0"].shape[0]):
            key = (round(float(d["phi"][s]), 6), float(f"{float(d['gamma0'][s]):.10g}"),
                   float(f"{w:.10g}"))
            rec = {"G_storage": d["G_storage"][s], "G_loss": d["G_loss"][s],
                   "G_T": o["analysis/G_T"][s], "Gpp_T": o["analysis/Gpp_T"][s],
                   "hh_ratio": o["analysis/higher_harmonic_ratio"][s],
                   "fraction_absorbing": float(o["analysis/absorbing"][s]),
                   "N_cc": float(d["N_cc"][s])}
            buckets.setdefault(key, []).append(rec)
    rows = []
    for (phi, g0, w), recs in sorted(buckets.items()):
        n_abs = sum(r["fraction_absorbing"] for r in recs)
        use = [r for r in recs if r["fraction_absorbing"]] if absorbing_only else recs
        row = {"phi": phi, "gamma0": g0, "omega": w, "samples": len(recs),
               "absorbing": int(n_abs), "fraction_absorbing": n_abs / len(recs),
               "fraction_absorbing_se": float(np.sqrt(max(n_abs * (len(recs) - n_abs), 0))
                                              / len(recs) / np.sqrt(max(len(recs) - 1, 1)))}
        for col in ("G_storage", "G_loss", "G_T", "Gpp_T", "hh_ratio", "N_cc"):
            if use:
                m, se = moduli.ensemble_mean(np.array([r[col] for r in use], float))
                row[col], row[col + "_se"] = float(m), float(se)
            else:
                row[col], row[col + "_se"] = float("nan"), float("nan")
        rows.append(row)
    return rows


def yield_rows(rows):
    """γ_c bracket per (φ, ω) from the fraction absorbing against γ0."""
    import numpy as np

    from jamshear.analysis import states

    out = []
    for phi, w in sorted({(r["phi"], r["omega"]) for r in rows}):
        sel = [r for r in rows if r["phi"] == phi and r["omega"] == w]
        if len(sel) < 2:
            continue
        lo, hi = states.yield_bracket(np.array([r["gamma0"] for r in sel]),
                                      np.array([r["fraction_absorbing"] for r in sel]))
        out.append({"phi": phi, "omega": w, "gamma_c_lo": float(lo), "gamma_c_hi": float(hi)})
    return out


def _pm(r, col, fmt="{:.5g}"):
    return f"{fmt.format(r[col])}±{r[col + '_se']:.2g}"


def format_table(rows, yields) -> str:
    head = (f"{'phi':>7} {'gamma0':>9} {'omega':>8} {'S':>3} {'G_storage':>17} {'G_loss':>17} "
            f"{'G_T':>17} {'Gpp_T':>17} {'hh_ratio':>15} {'absorbing':>13} {'N_cc':>13}")
    lines = [head]
    for r in rows:
        lines.append(
            f"{r['phi']:>7.4g} {r['gamma0']:>9.3g} {r['omega']:>8.2g} {r['samples']:>3d} "
            f"{_pm(r, 'G_storage'):>17} {_pm(r, 'G_loss'):>17} {_pm(r, 'G_T'):>17} "
            f"{_pm(r, 'Gpp_T'):>17} {_pm(r, 'hh_ratio', '{:.2g}'):>15} "
            f"{_pm(r, 'fraction_absorbing', '{:.2f}'):>13} {_pm(r, 'N_cc', '{:.3g}'):>13}")
    for y in yields:
        lines.append(f"yield: phi={y['phi']:.4g} omega={y['omega']:.2g}: "
                     f"{y['gamma_c_lo']:.3g} < gamma_c < {y['gamma_c_hi']:.3g}")
    return "\n".join(lines)


def run(args) -> int:
    import csv
    import json
    import sys

    results = [analyze_file(p, args.d_c) for p in args.runs]
    if not args.no_write:
        for res in results:
            write_back(res["path"], res["out"], {"d_c": res["d_c"]})
    rows = group_rows(results, args.absorbing_only)
    yields = yield_rows(rows)
    if args.json:
        print(json.dumps({"groups": rows, "yield": yields}, indent=1))
    elif args.csv:
        fields = list(rows[0].keys()) if rows else list(COLUMNS)
        w = csv.DictWriter(sys.stdout, fieldnames=fields)
        w.writeheader()
        w.writerows(rows)
    else:
        print(format_table(rows, yields))
    return 0
