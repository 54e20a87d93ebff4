"""The result of a run: :class:`RunResult`, and :func:`read_run` to get one from a file.

Every protocol (the oscillatory run, overdamped or underdamped, and AQS) returns a
:class:`RunResult`; :func:`jamshear.write_run` writes it and :func:`read_run` gives it
back. The fields are the datasets of the run file (jamshear/schema.py, docs/file-format.md)
with ``/`` written ``_`` (``fourier/R`` → ``fourier_R``); ``attrs`` holds the run's
parameters (ω, Δt, cycles, K, d_c, …). Optional fields are ``None`` where a protocol or
an older file does not have them.
"""

from __future__ import annotations

import dataclasses
import warnings
from typing import Any, Optional

import numpy as np

from jamshear import schema

Array = np.ndarray
Opt = Optional[np.ndarray]


@dataclasses.dataclass(frozen=True, eq=False)
class RunResult:
    """Datasets of one run of S samples (shapes and units: jamshear/schema.py ``RUN``).

    ``S`` samples, ``N`` disks, ``K`` harmonics, ``C`` cycles, ``P`` pair slots, ``T``
    recorded phases, ``m`` = m_max. Units: ``d0`` lengths, ``k`` moduli and stresses,
    ``k d0^2`` energies, ``rad`` phases.
    """

    G_storage: Array  # (S,) [k] G' of the last cycle (Eq. 4)
    G_loss: Array  # (S,) [k] G'' of the last cycle (Eq. 5)
    G_storage_n: Array  # (S, K) [k] harmonics G'_n, last cycle
    G_loss_n: Array  # (S, K) [k] harmonics G''_n, last cycle
    strobe_positions: Array  # (S, C+1, N, 2) [d0] cycle ends, unwrapped; 0 = packing
    fourier_R: Array  # (S, N, 2) [d0] loop centres R_i (Eq. 9)
    fourier_a: Array  # (S, K, N, 2) [d0] sine coefficients a_i^(n) (Eq. 10)
    fourier_b: Array  # (S, K, N, 2) [d0] cosine coefficients b_i^(n) (Eq. 11)
    N_cc: Array  # (S,) [1] contact changes Σ_p ⌊t_p/2⌋ in the last cycle
    diameters: Array  # (S, N) [d0]
    box_size: Array  # (S,) [d0] L
    phi: Array  # (S,) [1] packing fraction
    gamma0: Array  # (S,) [1] strain amplitude
    attrs: dict = dataclasses.field(default_factory=dict)  # ω [1/τ0], dt [τ0], cycles, K, …
    G_storage_cycle: Opt = None  # (S, C) [k]
    G_loss_cycle: Opt = None  # (S, C) [k]
    G_storage_n_cycle: Opt = None  # (S, C, K) [k]
    G_loss_n_cycle: Opt = None  # (S, C, K) [k]
    dr_m: Opt = None  # (S, C, m) [d0] Σ_i |r_i(nT) − r_i((n−m)T)|/N
    dr: Opt = None  # (S, C) [d0] min_m dr_m
    period: Opt = None  # (S,) [1]
    absorbing: Opt = None  # (S,) bool, dr(n_c) < d_c
    contact_toggles: Opt = None  # (S, P) [1] contact changes t_p per pair slot
    pair_G_storage: Opt = None  # (S, P) [k] per-pair share of G'
    pair_G_loss: Opt = None  # (S, P) [k] per-pair share of G''
    pair_i: Opt = None  # (S, P) [1]
    pair_j: Opt = None  # (S, P) [1]
    final_positions: Opt = None  # (S, N, 2) [d0] wrapped into [0, L)²
    trajectory_positions: Opt = None  # (S, T, N, 2) [d0] unwrapped, last recorded cycles
    trajectory_sigma: Opt = None  # (S, T) [k]
    trajectory_theta: Opt = None  # (T,) [rad]
    trajectory_z_mean: Opt = None  # (S, T) [1]
    energy_work: Opt = None  # (S, C) [k d0^2]
    energy_dissipated: Opt = None  # (S, C) [k d0^2]
    energy_kinetic_sum: Opt = None  # (S, C) [k d0^2]
    energy_potential: Opt = None  # (S, C+1) [k d0^2]
    energy_kinetic: Opt = None  # (S, C+1) [k d0^2]
    aqs_sigma: Opt = None  # (S, M) [k] AQS only
    aqs_gamma: Opt = None  # (S, M) [1]
    aqs_theta: Opt = None  # (M,) [rad]
    aqs_sigma_cycle: Opt = None  # (S, C, M) [k]
    aqs_dissipated: Opt = None  # (S, C) [k d0^2]
    aqs_iterations: Opt = None  # (S, C) [1]
    aqs_max_force: Opt = None  # (S,) [k d0]
    sample_index: Opt = None  # (S,) [1] sweeps: index in the packing file
    integrator_force_evaluations: Opt = None  # (S,) [1] force evaluations of the run
    integrator_accepted_steps: Opt = None  # (S,) [1] accepted time steps
    integrator_rejected_steps: Opt = None  # (S,) [1] rejected time steps (RKC)
    integrator_max_stages: Opt = None  # (S,) [1] most stages in one step (Euler: 1)
    extra: dict = dataclasses.field(default_factory=dict)  # datasets not in the schema

    # ------------------------------------------------------------ construction

    @classmethod
    def from_data(cls, data: dict[str, Any], attrs: dict | None = None) -> "RunResult":
        """Build from ``{dataset name: array}`` (the file's names, ``fourier/R`` …)."""
        known = schema.by_name("run")
        kw, extra = {}, {}
        for name, val in data.items():
            if name in known:
                kw[known[name].field] = np.asarray(val)
            else:
                extra[name] = np.asarray(val)
        missing = [d.name for d in schema.RUN if d.required and d.field not in kw]
        if missing:
            raise KeyError(f"a run result needs datasets {missing}")
        return cls(**kw, attrs=dict(attrs or {}), extra=extra)

    @property
    def data(self) -> dict[str, np.ndarray]:
        """``{dataset name: array}`` of the present datasets, as in the file."""
        out = {}
        for d in schema.RUN:
            v = getattr(self, d.field)
            if v is not None:
                out[d.name] = v
        out.update(self.extra)
        return out

    def replace(self, **changes) -> "RunResult":
        return dataclasses.replace(self, **changes)

    def __getitem__(self, key):
        """The former dict form ``result["data"]`` / ``result["attrs"]`` (deprecated)."""
        if key in ("data", "attrs"):
            warnings.warn("result['data'] / result['attrs'] is deprecated: use the "
                          "RunResult fields (result.G_storage, …), result.data or "
                          "result.attrs", DeprecationWarning, stacklevel=2)
            return self.data if key == "data" else self.attrs
        raise KeyError(key)

    # ------------------------------------------------------------ sizes

    @property
    def n_samples(self) -> int:
        return int(self.G_storage.shape[0])

    @property
    def n_particles(self) -> int:
        return int(self.diameters.shape[1])

    @property
    def K(self) -> int:
        return int(self.G_storage_n.shape[1])

    @property
    def omega(self) -> float:
        return float(self.attrs.get("omega", np.nan))

    def __repr__(self) -> str:
        a = self.attrs
        return (f"RunResult(S={self.n_samples}, N={self.n_particles}, K={self.K}, "
                f"omega={a.get('omega')}, cycles={a.get('cycles')}, "
                f"dynamics={a.get('dynamics')!r})")

    def select(self, idx) -> "RunResult":
        """The samples ``idx`` (index array, list or slice) as a new result."""
        idx = np.arange(self.n_samples)[idx] if isinstance(idx, slice) else np.asarray(idx)
        kw = {}
        for d in schema.RUN:
            v = getattr(self, d.field)
            if v is not None and d.per_sample:
                kw[d.field] = np.asarray(v)[idx]
        attrs = dict(self.attrs)
        attrs["samples"] = int(np.size(idx))
        g0 = kw["gamma0"]
        attrs.pop("gamma0", None)
        if g0.size and np.all(g0 == g0.flat[0]):
            attrs["gamma0"] = float(g0.flat[0])
        return self.replace(**kw, attrs=attrs)

    # ------------------------------------------------------------ frames

    def to_pandas(self):
        """One row per sample: φ, γ0, ω, G', G'', dr, absorbing, period, N_cc, the
        harmonics ``G_storage_n{n}``, ``G_loss_n{n}`` (all in the units of the schema:
        moduli [k], dr [d0]). Needs pandas (``pip install 'jamshear[frames]'``)."""
        pd = _optional("pandas")
        S = self.n_samples
        cols = {"sample": np.arange(S), "phi": self.phi, "gamma0": self.gamma0,
                "omega": np.full(S, self.omega), "G_storage": self.G_storage,
                "G_loss": self.G_loss}
        if self.dr is not None:
            cols["dr"] = self.dr[:, -1]
        for name in ("absorbing", "period", "N_cc", "sample_index"):
            v = getattr(self, name)
            if v is not None:
                cols[name] = v
        for n in range(1, self.K + 1):
            cols[f"G_storage_n{n}"] = self.G_storage_n[:, n - 1]
            cols[f"G_loss_n{n}"] = self.G_loss_n[:, n - 1]
        return pd.DataFrame(cols).set_index("sample")

    def to_xarray(self):
        """An ``xarray.Dataset`` of the per-sample, per-cycle and per-harmonic arrays with
        labelled dimensions ``sample``, ``cycle`` (1..C), ``n`` (1..K), ``particle``,
        ``xy``; coordinates φ, γ0 per sample; ``units`` in each variable's attrs. Needs
        xarray (``pip install 'jamshear[frames]'``)."""
        xr = _optional("xarray")
        dims = {"(S,)": ("sample",), "(S, K)": ("sample", "n"), "(S, C)": ("sample", "cycle"),
                "(S, C, K)": ("sample", "cycle", "n"), "(S, N, 2)": ("sample", "particle", "xy"),
                "(S, K, N, 2)": ("sample", "n", "particle", "xy"),
                "(S, N)": ("sample", "particle"), "(S, C+1)": ("sample", "cycle_end")}
        S, K = self.n_samples, self.K
        vars_ = {}
        for d in schema.RUN:
            v = getattr(self, d.field)
            if v is None or d.shape not in dims or d.name in ("phi", "gamma0"):
                continue
            vars_[d.field] = (dims[d.shape], np.asarray(v), {"units": d.units,
                                                             "long_name": d.meaning})
        coords = {"sample": np.arange(S), "n": np.arange(1, K + 1), "xy": ["x", "y"],
                  "phi": ("sample", self.phi), "gamma0": ("sample", self.gamma0)}
        if self.G_storage_cycle is not None:
            coords["cycle"] = np.arange(1, self.G_storage_cycle.shape[1] + 1)
        if self.energy_potential is not None:
            coords["cycle_end"] = np.arange(self.energy_potential.shape[1])
        attrs = {k: v for k, v in self.attrs.items()
                 if isinstance(v, (int, float, str, np.integer, np.floating))}
        return xr.Dataset(vars_, coords=coords, attrs=attrs)


def _optional(module: str):
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError:
        raise ImportError(f"this needs the optional package {module!r}: "
                          f"pip install 'jamshear[frames]' (or pip install {module})") from None


# ------------------------------------------------------------------ file


def read_run(path) -> RunResult:
    """Read a run file (``kind="run"``, docs/file-format.md) into a :class:`RunResult`.

    Datasets of the ``analysis/`` group (written by older ``jamshear analyze``) are
    skipped. Raises :class:`jamshear.io.FileFormatError` naming the path if the file is
    missing, of another kind or version, damaged, or lacks a required dataset or the
    attribute ``omega``."""
    from jamshear.io import FileFormatError, open_h5, read_attrs

    data = {}
    with open_h5(path, kind="run") as f:
        try:
            f.visititems(lambda name, obj: data.__setitem__(name, np.asarray(obj[()]))
                         if hasattr(obj, "shape") and not name.startswith("analysis/")
                         else None)
        except (OSError, RuntimeError, ValueError, TypeError) as e:
            raise FileFormatError(f"cannot read the datasets of {str(path)!r} "
                                  f"(truncated or corrupt?): {e}") from None
        attrs = read_attrs(f)
    missing = [d.name for d in schema.RUN if d.required and d.name not in data]
    if missing:
        raise FileFormatError(f"{str(path)!r} lacks datasets {missing} of a run file")
    if "omega" not in attrs:
        raise FileFormatError(f"{str(path)!r} has no attribute omega")
    for k in ("kind", "schema_version"):
        attrs.pop(k, None)
    return RunResult.from_data(data, attrs)


def concat(results, sources=None) -> RunResult:
    """Join results along the sample axis (same ω, Δt, cycles, K, N and recording
    settings; the caller checks). Per-sample datasets are concatenated; pair-slot
    datasets are padded to the widest (pair indices with −1, the rest with 0);
    ``trajectory/theta`` and ``aqs/theta`` are taken from the first. Attributes of the
    first are kept; ``packing_hash`` becomes the list of the inputs' hashes."""
    results = list(results)
    pair_fill = {"pair_i": -1, "pair_j": -1}
    kw = {}
    for d in schema.RUN:
        vals = [getattr(r, d.field) for r in results]
        present = [v is not None for v in vals]
        if not any(present):
            continue
        if not all(present):
            raise ValueError(f"dataset {d.name} is present in some results only")
        if not d.per_sample:
            kw[d.field] = vals[0]
        elif d.shape == "(S, P)":
            width = max(v.shape[1] for v in vals)
            kw[d.field] = np.concatenate([np.pad(v, ((0, 0), (0, width - v.shape[1])),
                                                 constant_values=pair_fill.get(d.field, 0))
                                          for v in vals])
        else:
            kw[d.field] = np.concatenate(vals)
    extra_keys = set(results[0].extra)
    extra = {k: np.concatenate([r.extra[k] for r in results]) for k in extra_keys
             if all(k in r.extra for r in results)}
    a0 = dict(results[0].attrs)
    for k in ("jamshear_version",):
        a0.pop(k, None)
    a0["samples"] = int(sum(r.n_samples for r in results))
    if sources is not None:
        a0["merged_from"] = [str(s) for s in sources]
    hashes = []
    for r in results:
        h = r.attrs.get("packing_hash")
        hashes.extend(h if isinstance(h, list) else [h])
    a0["packing_hash"] = hashes
    g0 = kw["gamma0"]
    a0.pop("gamma0", None)
    if np.all(g0 == g0[0]):
        a0["gamma0"] = float(g0[0])
    return RunResult(**kw, attrs=a0, extra=extra)
