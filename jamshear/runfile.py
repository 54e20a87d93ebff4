"""What a run produces: host-side records, checkpoint packing, the result dict and the
run file (docs/file-format.md, "Run file" and "Checkpoint")."""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jamshear import accumulate as A
from jamshear import pairs as P
from jamshear.analysis import contacts as C
from jamshear.analysis import fourier as F
from jamshear.analysis import states as ST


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


def results(state, acc, tracker, system, config, osc, lp, packings, phash, meta, scheme,
            stats=None):
    n_step, K = osc.steps_per_cycle, config.K
    Gn = tracker.G_cycle[:, -1]
    Gppn = tracker.Gpp_cycle[:, -1]
    R, a, b = F.coefficients_from_sums(acc.sum_r, acc.sum_r_sin, acc.sum_r_cos, n_step)
    R = np.asarray(R + acc.r_start)
    L = np.asarray(system.L)
    dr_m = np.asarray(ST.displacements(jnp.asarray(tracker.strobe), config.m_max))
    dr, period, absorbing = ST.state(dr_m, config.d_c)
    final = np.mod(np.asarray(system.L[:, None, None] * state.s), L[:, None, None])
    data = {
        "G_storage": Gn[:, 0], "G_loss": Gppn[:, 0],
        "G_storage_n": Gn, "G_loss_n": Gppn,
        "G_storage_cycle": tracker.G_cycle[:, :, 0], "G_loss_cycle": tracker.Gpp_cycle[:, :, 0],
        "G_storage_n_cycle": tracker.G_cycle, "G_loss_n_cycle": tracker.Gpp_cycle,
        "strobe_positions": tracker.strobe,
        "dr_m": dr_m, "dr": np.asarray(ST.dr_series(jnp.asarray(dr_m))),
        "period": np.asarray(period), "absorbing": np.asarray(absorbing),
        "fourier/R": np.mod(R, L[:, None, None]), "fourier/a": np.asarray(a),
        "fourier/b": np.asarray(b),
        "N_cc": np.asarray(C.n_cc(acc.toggles)),
        "contact_toggles": np.asarray(acc.toggles),
        "pair_G_storage": np.asarray(2.0 * acc.pair_sin / (n_step * system.gamma0[:, None])),
        "pair_G_loss": np.asarray(2.0 * acc.pair_cos / (n_step * system.gamma0[:, None])),
        "pair_i": np.asarray(state.pairs.i), "pair_j": np.asarray(state.pairs.j),
        "final_positions": final,
        "trajectory/positions": tracker.traj, "trajectory/sigma": tracker.traj_sigma,
        "trajectory/theta": tracker.traj_theta, "trajectory/z_mean": tracker.contact_z,
        "energy/work": tracker.energy_flow[..., 0],
        "energy/dissipated": tracker.energy_flow[..., 1],
        "energy/kinetic_sum": tracker.energy_flow[..., 2],
        "energy/potential": tracker.potential,
        "energy/kinetic": tracker.kinetic,
        "diameters": packings.diameters, "box_size": packings.box_size,
        "phi": packings.phi, "gamma0": np.asarray(config.gamma0),
    }
    g0 = np.asarray(config.gamma0)
    attrs = {
        "omega": config.omega, "dt": config.dt, "dt_eff": osc.dt_eff,
        "steps_per_cycle": n_step, "cycles": config.cycles, "K": K,
        "dynamics": config.dynamics, "scheme": scheme,
        "k": config.k, "zeta": config.zeta, "d_c": config.d_c, "m_max": config.m_max,
        "skin": config.skin, "pair_capacity": lp.capacity, "record_cycles": config.record_cycles,
        "record_phases": config.record_phases, "packing_hash": phash,
        "N": packings.n_particles, "samples": packings.n_samples,
    }
    if np.all(g0 == g0[0]):
        attrs["gamma0"] = float(g0[0])
    # time integrator: name, tolerance (rkc only) and per-sample step statistics
    # (jamshear.run.integrator_stats; docs/integrators.md)
    integrator = getattr(config, "integrator", "euler")
    attrs["integrator"] = integrator
    if integrator == "rkc":
        attrs["atol"] = config.atol
    for k, v in (stats or {}).items():
        data[f"integrator/{k}"] = np.asarray(v)
    attrs.update(meta or {})
    return {"data": data, "attrs": attrs}


RUN_UNITS = {
    "G_storage": "k", "G_loss": "k", "G_storage_n": "k", "G_loss_n": "k",
    "G_storage_cycle": "k", "G_loss_cycle": "k", "G_storage_n_cycle": "k",
    "G_loss_n_cycle": "k", "pair_G_storage": "k", "pair_G_loss": "k",
    "strobe_positions": "d0", "dr_m": "d0", "dr": "d0",
    "fourier/R": "d0", "fourier/a": "d0", "fourier/b": "d0", "final_positions": "d0",
    "trajectory/positions": "d0", "trajectory/sigma": "k", "trajectory/theta": "rad",
    "diameters": "d0", "box_size": "d0",
}


def write_run(path, result: dict[str, Any]) -> None:
    """Write a :func:`run` result atomically as a ``kind="run"`` HDF5 file."""
    from jamshear.io import write_h5

    units = dict(RUN_UNITS)
    if result["attrs"].get("protocol") == "aqs":
        from jamshear.aqs import AQS_UNITS

        units.update(AQS_UNITS)
    write_h5(path, result["data"], result["attrs"], kind="run", units=units)
