"""Archive copies of a reproduce output directory, small enough to commit (results/README.md).

A long reproduce run (the medium scale: hours of CPU over several sessions of a machine
that keeps no files) is continued from its output directory, so that directory is kept
in the repository. Its run files are full size except for the recorded trajectories
``trajectory/positions`` ``(S, T, N, 2)`` float64, 16 kB per frame at N = 1000 (25 MB for
a 12-sample run, ~100 MB for a 52-sample one). The figures draw those trajectories for
one particle of a sample only, chosen by one of three rules (jamshear/reproduce/
figures.py): the largest first-harmonic Fourier amplitude ``|a⁽¹⁾_i| + |b⁽¹⁾_i|``
(Fig. 1 absorbing panel, S1, S15), the largest time-averaged non-affine offset
``|a⁽⁰⁾_i|`` (S11, S12), or the largest last-cycle stroboscopic displacement
``|r_i(n_c) − r_i(n_c − 1)|`` (Fig. 1 plastic panel). :func:`archive_run` keeps, for every
sample, the trajectories of those (at most three) particles and writes NaN for every
other particle, with gzip compression (NaN runs compress to almost nothing); every other
dataset and attribute is copied unchanged. The dataset carries the attribute
``archived`` naming the rule, and the file ``archived_from`` (the source path), so a
reader can tell an archive copy from a full run file.

    python -m jamshear.reproduce.archive OUT DEST   # packings, estimates, log, runs
    python -m jamshear.reproduce.archive report OUT docs/figures medium_ ["NOTE"]  # the report

:func:`publish_report` copies a reproduce report and its images under one prefix (the
committed ``docs/figures/quick_*`` and ``medium_*``), with the image links renamed.
"""

from __future__ import annotations

import re
import shutil
import sys
from pathlib import Path

import h5py
import numpy as np

TRAJ = "trajectory/positions"
IMAGE = re.compile(r"\]\(([^)/\s]+\.png)\)")  # ](name.png): an image next to report.md
RULE = ("trajectories kept for the particles the reproduce figures draw: per sample, "
        "argmax_i |a1_i|+|b1_i|, argmax_i |a0_i|, argmax_i |strobe_i(-1) - strobe_i(-2)| "
        "(jamshear/reproduce/archive.py); NaN elsewhere")


def figure_particles(a, b, strobe) -> np.ndarray:
    """``(S, 3)`` particle indices per sample drawn by the reproduce figures.

    Args:
      a, b: ``fourier/a``, ``fourier/b`` ``(S, K, N, 2)`` (K ≥ 2);
      strobe: ``strobe_positions`` ``(S, C, N, 2)`` (C ≥ 2), or None (third rule skipped:
        the first column is repeated).
    """
    norm = np.linalg.norm
    p1 = np.argmax(norm(a[:, 1], axis=-1) + norm(b[:, 1], axis=-1), axis=-1)
    p0 = np.argmax(norm(a[:, 0], axis=-1), axis=-1)
    if strobe is not None and strobe.shape[1] >= 2:
        ps = np.argmax(norm(strobe[:, -1] - strobe[:, -2], axis=-1), axis=-1)
    else:
        ps = p1
    return np.stack([p1, p0, ps], axis=-1)


def _copy_attrs(src, dst):
    for k, v in src.attrs.items():
        dst.attrs[k] = v


def archive_run(src, dst) -> dict:
    """Write an archive copy of the run file ``src`` to ``dst`` (module docstring).
    Returns ``{"kept": (S, 3) particle indices or None, "bytes": (src, dst) sizes}``."""
    src, dst = Path(src), Path(dst)
    dst.parent.mkdir(parents=True, exist_ok=True)
    kept = None
    tmp = dst.with_name(dst.name + ".tmp")
    with h5py.File(src, "r") as f, h5py.File(tmp, "w") as g:
        _copy_attrs(f, g)
        g.attrs["archived_from"] = str(src)

        def copy(name, obj):
            nonlocal kept
            if isinstance(obj, h5py.Group):
                _copy_attrs(obj, g.require_group(name))
                return
            if name != TRAJ:
                _copy_attrs(obj, g.create_dataset(name, data=obj[()]))
                return
            tr = obj[()]
            strobe = f["strobe_positions"][()] if "strobe_positions" in f else None
            kept = figure_particles(f["fourier/a"][()], f["fourier/b"][()], strobe)
            out = np.full_like(tr, np.nan)
            for s, ps in enumerate(kept):
                out[s, :, ps] = tr[s, :, ps]
            chunks = (1, tr.shape[1], min(tr.shape[2], 1024), tr.shape[3])
            d = g.create_dataset(name, data=out, compression="gzip", compression_opts=6,
                                 shuffle=True, chunks=chunks)
            _copy_attrs(obj, d)
            d.attrs["archived"] = RULE

        f.visititems(copy)
    tmp.replace(dst)
    return {"kept": kept, "bytes": (src.stat().st_size, dst.stat().st_size)}


def archive_dir(out, dest, log=print) -> list[str]:
    """Archive a reproduce output directory ``out`` into ``dest``: packings and estimates
    copied, ``runs/*.h5`` through :func:`archive_run` (checkpoints are not copied: only
    finished runs are archived). Returns the files written (relative to ``dest``)."""
    out, dest = Path(out), Path(dest)
    written = []
    for p in sorted(out.glob("packings_*.h5")) + sorted(out.glob("estimate_*.json")):
        shutil.copy2(p, dest / p.name)
        written.append(p.name)
    for p in sorted((out / "runs").glob("*.h5")):
        r = archive_run(p, dest / "runs" / p.name)
        log(f"{p.name}: {r['bytes'][0] / 1e6:.1f} MB -> {r['bytes'][1] / 1e6:.1f} MB")
        written.append(f"runs/{p.name}")
    return written


def publish_report(out, dest, prefix: str, note: str = "") -> list[str]:
    """Copy ``out/report.md`` to ``dest/<prefix>report.md`` and every image it links,
    ``out/<name>.png``, to ``dest/<prefix><name>.png``, with the links renamed to match;
    ``note`` (a Markdown paragraph) goes under the report's title. Returns the files
    written (relative to ``dest``)."""
    out, dest = Path(out), Path(dest)
    text = (out / "report.md").read_text()
    names = sorted(set(IMAGE.findall(text)))
    other = [t for t in re.findall(r"\]\(([^)]*)\)", text)
             if t.lower().split()[0:1] and t.lower().split()[0].endswith(".png")
             and t not in names]
    if other:  # a link this copy would leave pointing at nothing
        raise ValueError(f"report links images publish_report does not copy: {other}")
    for n in names:
        shutil.copy2(out / n, dest / f"{prefix}{n}")
    text = IMAGE.sub(lambda m: f"]({prefix}{m.group(1)})", text)
    if note:  # a quoted paragraph under the title (the report's first line)
        head, _, rest = text.partition("\n")
        quoted = "\n".join(f"> {x}" if x else ">" for x in note.strip().splitlines())
        text = f"{head}\n\n{quoted}\n{rest}"
    (dest / f"{prefix}report.md").write_text(text)
    return [f"{prefix}report.md"] + [f"{prefix}{n}" for n in names]


if __name__ == "__main__":
    if len(sys.argv) in (5, 6) and sys.argv[1] == "report":
        publish_report(*sys.argv[2:5], note=sys.argv[5] if len(sys.argv) == 6 else "")
    elif len(sys.argv) == 3:
        archive_dir(sys.argv[1], sys.argv[2])
    else:
        sys.exit("usage: python -m jamshear.reproduce.archive OUT DEST\n"
                 "       python -m jamshear.reproduce.archive report OUT DEST PREFIX [NOTE]")
