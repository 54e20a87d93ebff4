"""Parameter sweeps φ × γ0 × ω from a TOML file, split into parts for many processes.

A sweep directory holds ``packings/phi_<φ>.h5`` (one file per φ, S samples each),
``runs/omega_<ω>_batch_<k>.h5`` (every φ × γ0 × sample combination of one ω shares a
batch, split into batches of at most ``batch_size`` samples) and, once every batch of an
ω exists, the merged ``omega_<ω>.h5``. Tasks are numbered in a fixed order and task t
belongs to part ``t mod parts``; a part skips tasks whose output exists and resumes
from their checkpoints, so a lost process's part can be re-run alone
(``jamshear sweep cfg.toml --part P --parts Q``).

TOML keys (all under ``[sweep]``; unknown keys are errors)::

    n = 256                 # disks per packing (even)
    phi = [0.87, 0.86]      # packing fractions
    gamma0 = [1e-3, 1e-2]   # strain amplitudes
    omega = [1e-2]          # angular frequencies
    samples = 4             # packings per φ
    seed = 1                # packing seed (φ index i uses seed + i)
    cycles = 20             # cycles per run
    dt = 0.05               # requested time step
    K = 5                   # harmonics
    record_cycles = 2       # optional
    record_phases = 256     # optional
    skin = 0.3              # optional
    dynamics = "overdamped" # optional
    integrator = "rkc"      # optional: "rkc" (adaptive, default) | "euler" (docs/integrators.md)
    atol = 1e-8             # optional: rkc tolerance on positions [d0]
    batch_size = 64         # optional: most samples per batch
    checkpoint_interval = 300.0  # optional [s]
    [sweep.packings]        # optional: existing packing files, key = φ as a string
    "0.87" = "p087.h5"
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from jamshear.checks import ParameterError, check_n_particles, check_range
from jamshear.io import FileFormatError, Packings

_KEYS = {
    "n": int, "phi": list, "gamma0": list, "omega": list, "samples": int, "seed": int,
    "cycles": int, "dt": float, "K": int, "record_cycles": int, "record_phases": int,
    "skin": float, "dynamics": str, "integrator": str, "atol": float, "batch_size": int, "checkpoint_interval": float,
    "packings": dict,
}
_REQUIRED = ("n", "phi", "gamma0", "omega")


class SweepConfig(NamedTuple):
    n: int
    phi: tuple
    gamma0: tuple
    omega: tuple
    samples: int = 4
    seed: int = 1
    cycles: int = 20
    dt: float = 0.05
    K: int = 5
    record_cycles: int | None = None
    record_phases: int | None = None
    skin: float = 0.3
    dynamics: str = "overdamped"
    integrator: str | None = None  # None: rkc (overdamped), the fixed-step scheme otherwise
    atol: float = 1e-8
    batch_size: int = 64
    checkpoint_interval: float = 300.0
    packings: tuple = ()  # ((phi, path), ...)


def load_config(path) -> SweepConfig:
    """Read and validate a sweep TOML file (errors name the key and the file)."""
    path = Path(path)
    if not path.exists():
        raise FileFormatError(f"sweep file not found: {str(path)!r}")
    try:
        doc = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise FileFormatError(f"{str(path)!r} is not valid TOML: {e}") from None
    extra = set(doc) - {"sweep"}
    if extra or "sweep" not in doc:
        raise ParameterError(f"{path}: expected one [sweep] table, found {sorted(doc)}")
    return parse_config(doc["sweep"], where=str(path))


def parse_config(d: dict[str, Any], where: str = "sweep") -> SweepConfig:
    unknown = sorted(set(d) - set(_KEYS))
    if unknown:
        raise ParameterError(f"{where}: unknown key(s) {unknown}; allowed: {sorted(_KEYS)}")
    missing = [k for k in _REQUIRED if k not in d]
    if missing:
        raise ParameterError(f"{where}: missing key(s) {missing}")
    for k, v in d.items():
        typ = _KEYS[k]
        ok = isinstance(v, typ) or (typ is float and isinstance(v, int))
        if typ is int and isinstance(v, bool):
            ok = False
        if not ok:
            raise ParameterError(f"{where}: {k}={v!r} must be of type {typ.__name__}")
    n = check_n_particles(d["n"])
    lists = {}
    for k in ("phi", "gamma0", "omega"):
        v = d[k]
        if not v:
            raise ParameterError(f"{where}: {k} must be a non-empty list")
        lists[k] = tuple(float(x) for x in v)
    for p in lists["phi"]:
        check_range("phi", p, 0.0, 1.0, lo_open=True, hi_open=True)
    for g in lists["gamma0"]:
        check_range("gamma0", g, 0.0, 0.5)
    for w in lists["omega"]:
        check_range("omega", w, 0.0, None, lo_open=True)
    cfg = SweepConfig(n=n, **lists, **{k: d[k] for k in d if k not in ("n", *lists,
                                                                         "packings")})
    check_range("samples", cfg.samples, 1, None, integer=True)
    check_range("cycles", cfg.cycles, 1, None, integer=True)
    check_range("dt", cfg.dt, 0.0, None, lo_open=True)
    check_range("batch_size", cfg.batch_size, 1, None, integer=True)
    check_range("checkpoint_interval", cfg.checkpoint_interval, 0.0, None)
    pk = []
    for key, val in d.get("packings", {}).items():
        try:
            phi = float(key)
        except ValueError:
            raise ParameterError(f"{where}: packings key {key!r} is not a φ value") from None
        if phi not in lists["phi"]:
            raise ParameterError(f"{where}: packings given for phi={phi} not in phi list")
        pk.append((phi, str(val)))
    return cfg._replace(packings=tuple(pk))


# ------------------------------------------------------------------ the plan


class RunTask(NamedTuple):
    omega: float
    batch: int
    members: tuple  # ((phi, gamma0, sample), ...)


def packing_path(root: Path, cfg: SweepConfig, phi: float) -> Path:
    given = dict(cfg.packings)
    if phi in given:
        return Path(given[phi])
    return root / "packings" / f"phi_{phi:.4f}.h5"


def run_tasks(cfg: SweepConfig) -> list[RunTask]:
    combos = [(p, g, s) for p in cfg.phi for g in cfg.gamma0 for s in range(cfg.samples)]
    tasks = []
    for w in cfg.omega:
        for b in range(0, len(combos), cfg.batch_size):
            tasks.append(RunTask(w, b // cfg.batch_size, tuple(combos[b:b + cfg.batch_size])))
    return tasks


def run_path(root: Path, task: RunTask) -> Path:
    return root / "runs" / f"omega_{task.omega:g}_batch_{task.batch:03d}.h5"


def merged_path(root: Path, omega: float) -> Path:
    return root / f"omega_{omega:g}.h5"


def mine(index: int, part: int, parts: int) -> bool:
    return index % parts == part


# ------------------------------------------------------------------ execution


def prepare_packings(root: Path, cfg: SweepConfig, part: int, parts: int, log=print):
    from jamshear import packing
    from jamshear.io import write_packings

    for i, phi in enumerate(cfg.phi):
        path = packing_path(root, cfg, phi)
        if path.exists() or not mine(i, part, parts):
            continue
        log(f"preparing {cfg.samples} packings of N={cfg.n} at phi={phi} -> {path}")
        pk, st, _ = packing.prepare(cfg.n, phi, cfg.samples, cfg.seed + i)
        write_packings(path, pk, {"energy": st.energy, "pressure": st.pressure, "z": st.z,
                                  "n_rattlers": st.n_rattlers, "max_force": st.max_force},
                       {"N": cfg.n, "seed": cfg.seed + i, "phi_target": phi})


def _load_members(root: Path, cfg: SweepConfig, members) -> Packings:
    from jamshear.io import read_packings

    cache: dict[float, Packings] = {}
    rows = []
    for phi, _, s in members:
        if phi not in cache:
            pk, _ = read_packings(packing_path(root, cfg, phi))
            if pk.n_samples < cfg.samples or pk.n_particles != cfg.n:
                raise ParameterError(
                    f"packing file for phi={phi} has {pk.n_samples} samples of N="
                    f"{pk.n_particles}; the sweep needs {cfg.samples} of N={cfg.n}")
            cache[phi] = pk
        rows.append(cache[phi].select([s]))
    return Packings(*(np.concatenate([getattr(r, f) for r in rows]) for f in Packings._fields))


def execute(root, cfg: SweepConfig, part: int = 0, parts: int = 1, progress=True,
            barrier=None, log=print) -> list[Path]:
    """Run this part's share of the sweep; returns the run files it wrote."""
    from jamshear import __version__
    from jamshear import oscillatory as R

    root = Path(root)
    check_range("parts", parts, 1, None, integer=True)
    check_range("part", part, 0, parts - 1, integer=True)
    prepare_packings(root, cfg, part, parts, log)
    if barrier is not None:
        barrier("jamshear-sweep-packings")
    written = []
    for t, task in enumerate(run_tasks(cfg)):
        out = run_path(root, task)
        if out.exists() or not mine(t, part, parts):
            continue
        pk = _load_members(root, cfg, task.members)
        g0 = [m[1] for m in task.members]
        rc = R.make_config(g0, task.omega, samples=len(g0), dt=cfg.dt, cycles=cfg.cycles,
                           K=cfg.K, record_cycles=cfg.record_cycles,
                           record_phases=cfg.record_phases, skin=cfg.skin,
                           dynamics=cfg.dynamics, integrator=cfg.integrator,
                           atol=cfg.atol)
        ckpt = Path(str(out) + ".ckpt")
        log(f"part {part}/{parts}: omega={task.omega:g} batch {task.batch} "
            f"({len(g0)} samples){' (resuming)' if ckpt.exists() else ''}")
        meta = {"version": __version__, "sweep_task": t,
                "sample_index": [m[2] for m in task.members],
                "packing_files": sorted({str(packing_path(root, cfg, m[0]))
                                         for m in task.members})}
        res = R.run(pk, rc, checkpoint=ckpt, resume=ckpt.exists(), progress=progress,
                    checkpoint_interval=cfg.checkpoint_interval, meta=meta)
        res = res.replace(sample_index=np.array([m[2] for m in task.members]))
        R.write_run(out, res)
        ckpt.unlink(missing_ok=True)
        written.append(out)
    if barrier is not None:
        barrier("jamshear-sweep-runs")
    return written


def merge_ready(root, cfg: SweepConfig, log=print) -> list[Path]:
    """Merge the batches of every ω whose batches all exist into ``omega_<ω>.h5``."""
    root = Path(root)
    done = []
    tasks = run_tasks(cfg)
    for w in cfg.omega:
        files = [run_path(root, t) for t in tasks if t.omega == w]
        if all(f.exists() for f in files):
            merge_runs(files, merged_path(root, w))
            done.append(merged_path(root, w))
        else:
            missing = [str(f) for f in files if not f.exists()]
            log(f"omega={w:g}: {len(missing)} batch file(s) missing, not merged yet")
    return done


_SHARED = {"trajectory/theta"}
_MUST_MATCH = ("omega", "dt", "dt_eff", "steps_per_cycle", "cycles", "K", "dynamics",
               "integrator", "atol", "N",
               "record_cycles", "record_phases")


def merge_runs(files, out) -> None:
    """Concatenate run files along the sample axis (they must share ω, Δt, cycles, K,
    N and the recording settings); attributes of the first file are kept, per-file
    packing hashes are listed (:func:`jamshear.result.concat`)."""
    from jamshear.result import concat, read_run
    from jamshear.runfile import write_run

    files = [Path(f) for f in files]
    if not files:
        raise ParameterError("merge: no run files given")
    results = [read_run(f) for f in files]
    a0 = results[0].attrs
    for f, r in zip(files[1:], results[1:]):
        bad = [k for k in _MUST_MATCH if r.attrs.get(k) != a0.get(k)]
        if bad:
            raise ParameterError(f"merge: {f} differs from {files[0]} in {bad}")
        if set(r.data) != set(results[0].data):
            raise ParameterError(f"merge: {f} has other datasets than {files[0]}")
    write_run(out, concat(results, sources=files))
