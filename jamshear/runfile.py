"""What a run produces: host-side records, checkpoint packing, the one result assembly
(:func:`assemble`, a :class:`~jamshear.result.RunResult`) and the run file
(docs/file-format.md, "Run file" and "Checkpoint")."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from jamshear import accumulate as A
from jamshear import pairs as P
from jamshear import schema
from jamshear.analysis import contacts as C
from jamshear.analysis import states as ST
from jamshear.result import RunResult


class Tracker:
    """Host-side records that grow with cycles (never with steps)."""

    def __init__(self, S, N, K, cycles, rec_cycles, phases):
        self.G_cycle = np.full((S, cycles, K), np.nan)
        self.Gpp_cycle = np.full((S, cycles, K), np.nan)
        self.strobe = np.full((S, cycles + 1, N, 2), np.nan)
        self.traj = np.full((S, rec_cycles * phases, N, 2), np.nan)
        self.traj_sigma = np.full((S, rec_cycles * phases), np.nan)
        self.traj_theta = np.full(rec_cycles * phases, np.nan)
        self.contact_z = np.full((S, rec_cycles * phases), np.nan)
        self.energy_flow = np.full((S, cycles, 3), np.nan)
        self.potential = np.full((S, cycles + 1), np.nan)
        self.kinetic = np.full((S, cycles + 1), np.nan)

    def arrays(self):
        return dict(vars(self))

    @classmethod
    def from_arrays(cls, d):
        t = cls.__new__(cls)
        for k, v in d.items():
            setattr(t, k, v)
        return t


def json_ready(d):
    out = {}
    for k, v in d.items():
        if isinstance(v, tuple):
            v = list(v)
        out[k] = v
    return out


def pack(state, acc, tracker) -> dict[str, np.ndarray]:
    arrays = {f"state/{f}": v for f, v in state._asdict().items() if f != "pairs"}
    for f, v in state.pairs._asdict().items():
        arrays[f"pairs/{f}"] = v
    for f, v in acc._asdict().items():
        arrays[f"acc/{f}"] = v
    for f, v in tracker.arrays().items():
        arrays[f"tracker/{f}"] = v
    return {k: np.asarray(jax.device_get(v)) for k, v in arrays.items()}


def unpack(arrays, state_cls):
    pairs = P.PairList(**{f: jnp.asarray(arrays[f"pairs/{f}"]) for f in P.PairList._fields})
    state = state_cls(**{f: pairs if f == "pairs" else jnp.asarray(arrays[f"state/{f}"])
                         for f in state_cls._fields})
    acc = A.Accumulators(**{f: jnp.asarray(arrays[f"acc/{f}"])
                            for f in A.Accumulators._fields})
    tracker = Tracker.from_arrays({k.split("/", 1)[1]: v for k, v in arrays.items()
                                    if k.startswith("tracker/")})
    return state, acc, tracker


def results(state, acc, tracker, system, config, osc, lp, packings, phash, meta,
            scheme, stats=None) -> RunResult:
    """The :class:`RunResult` of an oscillatory run from its final stepper state, the
    accumulators and the per-cycle records."""
    n_step, K = osc.steps_per_cycle, config.K
    R, a, b, pair_G, pair_Gpp, toggles = jax.device_get(
        _finalize_measured(acc, system.gamma0, n_step))
    g0 = np.asarray(config.gamma0)
    data = {
        "G_storage_n_cycle": tracker.G_cycle, "G_loss_n_cycle": tracker.Gpp_cycle,
        "strobe_positions": tracker.strobe,
        "fourier/R": np.asarray(R), "fourier/a": np.asarray(a),
        "fourier/b": np.asarray(b),
        "contact_toggles": np.asarray(toggles),
        "pair_G_storage": np.asarray(pair_G), "pair_G_loss": np.asarray(pair_Gpp),
        "pair_i": np.asarray(state.pairs.i), "pair_j": np.asarray(state.pairs.j),
        "final_positions": np.asarray(system.L)[:, None, None] * np.asarray(state.s),
        "trajectory/positions": tracker.traj, "trajectory/sigma": tracker.traj_sigma,
        "trajectory/theta": tracker.traj_theta, "trajectory/z_mean": tracker.contact_z,
        "energy/work": tracker.energy_flow[..., 0],
        "energy/dissipated": tracker.energy_flow[..., 1],
        "energy/kinetic_sum": tracker.energy_flow[..., 2],
        "energy/potential": tracker.potential,
        "energy/kinetic": tracker.kinetic,
    }
    attrs = {
        "omega": config.omega, "dt": config.dt, "dt_eff": osc.dt_eff,
        "steps_per_cycle": n_step, "cycles": config.cycles, "K": K,
        "dynamics": config.dynamics, "scheme": scheme,
        "k": config.k, "zeta": config.zeta, "d_c": config.d_c, "m_max": config.m_max,
        "skin": config.skin, "pair_capacity": lp.capacity, "record_cycles": config.record_cycles,
        "record_phases": config.record_phases, "packing_hash": phash,
    }
    # time integrator: name, tolerance (rkc only) and per-sample step statistics
    # (jamshear.oscillatory.integrator_stats; docs/integrators.md)
    attrs["integrator"] = getattr(config, "integrator", "euler")
    if attrs["integrator"] == "rkc":
        attrs["atol"] = config.atol
    for k, v in (stats or {}).items():
        data[f"integrator/{k}"] = np.asarray(v)
    return assemble(data, attrs, packings, g0, meta)


@functools.partial(jax.jit, static_argnums=2)
def _finalize_measured(acc, gamma0, n_step: int):
    """The measured cycle's Fourier coefficients ``(R, a, b)``, per-pair moduli and
    contact toggles from its sums, one program."""
    return (*A.POSITIONS.finalize(acc, gamma0, n_step),
            *A.PAIR_STRESS.finalize(acc, gamma0, n_step),
            A.CONTACTS.finalize(acc, gamma0, n_step))


@functools.partial(jax.jit, static_argnums=(2, 3))
def _states(strobe, toggles, m_max: int, d_c: float):
    """``(dr_m, dr(n), period, absorbing, N_cc)`` of :mod:`jamshear.analysis.states`
    and :func:`~jamshear.analysis.contacts.n_cc`, one program."""
    dr_m = ST.displacements(strobe, m_max)
    _, period, absorbing = ST.state(dr_m, d_c)
    return dr_m, ST.dr_series(dr_m), period, absorbing, C.n_cc(toggles)


def assemble(data: dict, attrs: dict, packings, gamma0, meta=None) -> RunResult:
    """The one result assembly of every protocol (oscillatory, AQS).

    ``data`` holds the protocol's raw datasets by file name, among them
    ``G_storage_n_cycle``/``G_loss_n_cycle`` (S, C, K) [k], ``strobe_positions``
    (S, C+1, N, 2) [d0], ``fourier/R`` (S, N, 2) unwrapped, ``contact_toggles`` (S, P) and
    ``final_positions`` (S, N, 2) unwrapped. Derived here, once for all protocols: the
    last-cycle moduli G' = G'_1, G'_n (Eqs. 4, 5), the per-cycle G', the states
    (dr_m, dr, period, absorbing with threshold ``attrs["d_c"]``), N_cc = Σ_p ⌊t_p/2⌋,
    the wrapping of R and the final positions into [0, L)², the inputs per sample, and
    the ``gamma0`` attribute when all samples share one amplitude. ``meta`` updates the
    attributes last."""
    d = dict(data)
    L = np.asarray(packings.box_size)
    Gn, Gppn = np.asarray(d["G_storage_n_cycle"]), np.asarray(d["G_loss_n_cycle"])
    d.update({"G_storage": Gn[:, -1, 0], "G_loss": Gppn[:, -1, 0],
              "G_storage_n": Gn[:, -1], "G_loss_n": Gppn[:, -1],
              "G_storage_cycle": Gn[..., 0], "G_loss_cycle": Gppn[..., 0]})
    dr_m, dr_n, period, absorbing, n_cc = jax.device_get(_states(
        jnp.asarray(d["strobe_positions"]), jnp.asarray(d["contact_toggles"]),
        int(attrs["m_max"]), float(attrs["d_c"])))
    d.update({"dr_m": dr_m, "dr": dr_n, "period": period, "absorbing": absorbing,
              "N_cc": n_cc})
    for name in ("fourier/R", "final_positions"):
        d[name] = np.mod(np.asarray(d[name]), L[:, None, None])
    d.update({"diameters": packings.diameters, "box_size": packings.box_size,
              "phi": packings.phi, "gamma0": np.asarray(gamma0, np.float64)})
    attrs = {**attrs, "N": packings.n_particles, "samples": packings.n_samples}
    g0 = d["gamma0"]
    if np.all(g0 == g0[0]):
        attrs["gamma0"] = float(g0[0])
    attrs.update(meta or {})
    return RunResult.from_data(d, attrs)


RUN_UNITS = schema.units("run")


def write_run(path, result: RunResult) -> None:
    """Write a :class:`~jamshear.result.RunResult` atomically as a ``kind="run"`` HDF5
    file; every dataset gets its ``units`` attribute from jamshear/schema.py (datasets
    outside the schema, ``result.extra``, get ``units="unknown"``)."""
    from jamshear.io import write_h5

    if isinstance(result, dict):  # the former {"data", "attrs"} form
        result = RunResult.from_data(result["data"], result["attrs"])
    data = result.data
    units = {name: RUN_UNITS.get(name, "unknown") for name in data}
    write_h5(path, data, result.attrs, kind="run", units=units)
