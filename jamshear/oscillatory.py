"""The oscillatory-shear protocol (docs/model.md §2, §4–7): its parameters, their checks
and the run function.

``γ(t) = γ0 sin ωt`` on a batch of S samples (per-sample L, γ0 and diameters; common ω,
Δt). :func:`make_config` validates the parameters, :func:`check_time_step` refuses a Δt
beyond the stability limit, and :func:`run` hands the batch to the host driver
(:mod:`jamshear.driver`: chunk loop, checkpoints, signals, progress, overflow retry),
which calls the jitted chunks of the engine (:mod:`jamshear.engine`: batching, sharding,
jit); the result is assembled once (:func:`jamshear.runfile.results`) into a
:class:`~jamshear.result.RunResult`.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jamshear import driver as DR
from jamshear import engine as EN
from jamshear import pairs as P
from jamshear import runfile as RF
from jamshear.checks import ParameterError, check_range, require_x64
from jamshear.driver import Interrupted, RunFault  # noqa: F401  (public via this module)
from jamshear.dynamics.overdamped import max_eigenvalue
from jamshear.engine import DYNAMICS, LIST_HEADROOM, batch_mesh  # noqa: F401
from jamshear.io import Packings, packing_hash, save_checkpoint
from jamshear.protocol import Oscillation, check_gamma0, oscillation, strain  # noqa: F401
from jamshear.runfile import RUN_UNITS, write_run  # noqa: F401  (public via jamshear.run)


# Overdamped time steppers (docs/integrators.md): the paper's fixed-step Euler scheme, or
# adaptive RKC2 with an error tolerance on positions (jamshear.dynamics.rkc).
INTEGRATORS = ("euler", "rkc")
DEFAULT_ATOL = 1e-8  # [d0]; docs/integrators.md: G', G'' within ~1e-5 of the Δt → 0 limit


class RunConfig(NamedTuple):
    """Parameters of a run (all validated by :func:`make_config`)."""

    gamma0: tuple  # (S,) strain amplitude per sample
    omega: float
    dt: float
    cycles: int
    K: int = 5  # harmonics n = 1..K
    record_cycles: int = 2  # last cycles sampled for plots
    record_phases: int = 256  # samples per recorded cycle
    m_max: int = 4  # longest period looked for in dr_m
    d_c: float = 1e-4  # absorbing threshold [d0]
    skin: float = 0.3  # pair-list skin [d0]
    chunk_steps: int = 0  # steps per jitted chunk (0: automatic)
    k: float = 1.0
    zeta: float = 1.0
    dynamics: str = "overdamped"
    mass: float = 1.0  # particle mass m (underdamped only) [ζ τ0]
    eta: float | None = None  # normal dashpot η (underdamped only; None: sqrt(m k))
    integrator: str = "rkc"  # overdamped time stepper: "rkc" | "euler" (INTEGRATORS)
    atol: float = DEFAULT_ATOL  # rkc: absolute tolerance on positions [d0]


def make_config(gamma0, omega, *, samples: int, dt=0.05, cycles=20, K=5, record_cycles=None,
                record_phases=None, m_max=4, d_c=1e-4, skin=0.3, chunk_steps=0, k=1.0,
                zeta=1.0, dynamics="overdamped", mass=1.0, eta=None, integrator=None,
                atol=DEFAULT_ATOL) -> RunConfig:
    """Validate run parameters; ``gamma0`` is a scalar or one value per sample.

    ``integrator="rkc"`` (the default of the overdamped dynamics) integrates with adaptive
    RKC2 to the absolute position tolerance ``atol`` [d0]; ``dt`` then sets only the phase
    grid of chunk ends and recorded phases (and the first trial step), not the accuracy.
    ``integrator="euler"`` is the paper's fixed-step scheme (error O(Δt)); the underdamped
    dynamics has its own fixed-step scheme (``integrator=None`` resolves to ``"euler"``
    there). docs/integrators.md has the measurements behind the default."""
    g = np.asarray(gamma0, np.float64)
    if g.ndim > 1 or (g.ndim == 1 and g.size not in (1, samples)):
        raise ParameterError(f"gamma0 has {g.size} values for samples={samples}: give one "
                             f"amplitude, or one per sample ({samples})")
    g = np.broadcast_to(g, (samples,))
    check_gamma0(g)
    osc = oscillation(omega, dt, cycles)
    check_range("K", K, 1, 64, integer=True)
    if record_cycles is None:
        record_cycles = min(2, osc.cycles)
    check_range("record_cycles", record_cycles, 0, osc.cycles, integer=True)
    if record_phases is None:
        record_phases = min(256, osc.steps_per_cycle)
    check_range("record_phases", record_phases, 2, osc.steps_per_cycle, integer=True)
    check_range("m_max", m_max, 1, 64, integer=True)
    check_range("d_c", d_c, 0.0, None, lo_open=True)
    check_range("skin", skin, 0.0, 5.0, lo_open=True)
    check_range("chunk_steps", chunk_steps, 0, None, integer=True)
    check_range("k", k, 0.0, None, lo_open=True)
    check_range("zeta", zeta, 0.0, None, lo_open=True)
    if dynamics not in DYNAMICS:
        raise ParameterError(f"dynamics={dynamics!r} is not one of {sorted(DYNAMICS)}")
    check_range("mass", mass, 0.0, None, lo_open=True)
    if eta is not None:
        eta = check_range("eta", eta, 0.0, None)
    integrator, atol = _check_integrator(integrator, atol, dynamics)
    return RunConfig(tuple(float(x) for x in g), float(omega), float(dt), int(cycles),
                     int(K), int(record_cycles), int(record_phases), int(m_max),
                     float(d_c), float(skin), int(chunk_steps), float(k), float(zeta),
                     dynamics, float(mass), eta, integrator, atol)


def _check_integrator(integrator, atol, dynamics):
    """``integrator`` in INTEGRATORS (rkc: overdamped only; None: rkc for overdamped, the
    fixed-step scheme otherwise), ``0 < atol < 1e-3`` d0."""
    if integrator is None:
        integrator = "rkc" if dynamics == "overdamped" else "euler"
    if integrator not in INTEGRATORS:
        raise ParameterError(f"integrator={integrator!r} is not one of {list(INTEGRATORS)}")
    if integrator == "rkc" and dynamics != "overdamped":
        raise ParameterError(f"integrator='rkc' needs dynamics='overdamped' (got "
                             f"{dynamics!r}; the underdamped dynamics uses leapfrog)")
    atol = check_range("atol", atol, 0.0, 1e-3, lo_open=True, hi_open=True,
                       hint="absolute tolerance on positions in d0")
    return integrator, float(atol)


SCHEMES = {
    "overdamped": "euler-fractional (docs/model.md §2)",
    "rkc": "rkc2-fractional, adaptive (docs/model.md §13, docs/integrators.md)",
    "underdamped": "SLLOD leapfrog with normal dashpot (docs/model.md §9)",
}

# Former private names, kept as aliases while callers move to the engine's public ones
# (benchmarks/bench_integrators.py; tests/test_faults.py and tests/test_rkc.py replace
# ``_make_chunk`` and ``save_checkpoint`` here to inject faults: the run looks both up in
# this module at call time).
_make_chunk = EN.make_chunk
_factory = EN.stepper_for
stepper_factory = EN.stepper_factory


def integrator_stats(state, config: RunConfig, osc: Oscillation) -> dict:
    """Per-sample step statistics of the run, ``(S,)`` each: force evaluations, accepted
    and rejected steps, most stages in a step (Euler: one evaluation per step)."""
    if config.integrator == "rkc":
        return {k: np.asarray(jax.device_get(getattr(state, f))) for k, f in (
            ("force_evaluations", "nfev"), ("accepted_steps", "accepted"),
            ("rejected_steps", "rejected"), ("max_stages", "max_stages"))}
    S = state.s.shape[0]
    n = config.cycles * osc.steps_per_cycle
    return {"force_evaluations": np.full(S, n), "accepted_steps": np.full(S, n),
            "rejected_steps": np.zeros(S, np.int64), "max_stages": np.ones(S, np.int64)}


def check_time_step(pk: Packings, dt: float, k: float, zeta: float, skin: float,
                    dynamics: str = "overdamped", mass: float = 1.0) -> float:
    """Refuse Δt beyond the stability limit — Euler ``2ζ/λ_max`` (overdamped), leapfrog
    ``2 sqrt(m/λ_max)`` (underdamped) — with a 10 % margin for contacts that form during
    the run. Returns the limit."""
    s = pk.positions / pk.box_size[:, None, None]
    r_list = float(np.max(pk.diameters)) + skin
    cap = P.suggest_capacity(P.count_candidates(s, pk.box_size, 0.0, r_list))
    lam = []
    for b in range(pk.n_samples):
        pl = P.build(s[b], pk.diameters[b], pk.box_size[b], 0.0, r_list, cap)
        lam.append(float(max_eigenvalue(jnp.asarray(s[b]), pl, pk.box_size[b], k)))
    lam_max = max(max(lam), 1e-12)
    if dynamics == "underdamped":
        limit, name = 0.9 * 2.0 * np.sqrt(mass / lam_max), "leapfrog stability limit 2√(m/λ_max)"
    else:
        limit, name = 0.9 * 2.0 * zeta / lam_max, "Euler stability limit 2ζ/λ_max"
    if dt >= limit:
        raise ParameterError(
            f"dt={dt:g} is outside (0, {limit:.4g}): beyond the {name} with "
            f"λ_max={lam_max:.4g} k (10% margin)"
        )
    return limit


def run(packings: Packings, config: RunConfig, *, checkpoint: str | Path | None = None,
        resume: bool = False, checkpoint_interval: float = 300.0, progress: bool = True,
        check_dt: bool = True, meta: dict | None = None,
        capacity: int | None = None, devices=None, hook=None) -> RF.RunResult:
    """Run the oscillatory protocol on a batch of packings.

    Args:
      packings: S relaxed packings at γ = 0 (:class:`jamshear.io.Packings`).
      config: :func:`make_config` result.
      checkpoint: path of the checkpoint file (written atomically every
        ``checkpoint_interval`` seconds, at the end, and on SIGINT/SIGTERM).
      resume: continue from ``checkpoint`` (must match packings and config).
      check_dt: refuse Δt beyond the Euler stability limit (power iteration, 200 HVPs).
      capacity: initial pairs per sample (default: ``LIST_HEADROOM``, 1.05 × the count
        at the start in multiples of 64); overflow is detected and the chunk redone
        with more.
      devices: devices to shard the sample axis over (default: all local devices; at
        most S of them); the batch is padded with copies of its last sample to a
        multiple of their number and the padding is dropped from the results.
      hook: optional observer of the run (the command line's GSD dump and log lines;
        it never changes the numbers). Any of three methods, each optional:
        ``hook.frame_offsets(cycle)`` → step offsets ``0 ≤ o < n_step`` within cycle
        ``cycle`` (0-based) whose state ``hook.frame(cycle, offset, s, L, gamma)``
        receives (``s`` (S, N, 2) unwrapped fractional coordinates, ``L`` (S,), ``gamma``
        (S,) the strain then, γ0 sin(2π o/n_step)); offset 0 of cycle c is the end of
        cycle c − 1, and ``cycle = cycles`` (offset 0) the end of the run. Frames are
        passed before any checkpoint that follows them and never again after a resume,
        so a hook that keeps frames up to the checkpoint's step stays consistent.
        ``hook.cycle_end(cycle, info)`` after cycle ``cycle`` (1-based count of finished
        cycles): ``info`` holds ``G_storage``, ``G_loss`` (S,) of that cycle [k], ``dr``
        (S,) the mean displacement since the previous cycle end [d0], ``contacts``
        (S,) the number of contacts and ``wall_s`` (a float) the wall time since the
        previous cycle end [s] (of the whole batch; the first cycle's, since the run's
        set-up, includes the compilation of its chunks).
    Returns:
      a :class:`jamshear.RunResult` (fields, shapes and units: jamshear/result.py,
      docs/file-format.md "Run file").
    """
    require_x64()
    S = packings.n_samples
    if len(config.gamma0) != S:
        raise ParameterError(f"gamma0 has {len(config.gamma0)} values for {S} samples")
    # a batch smaller than the device count takes one device per sample: padding it
    # would run copies beside it (S = 1 on 2 CPU devices: 16 % slower, N = 1000 RKC)
    devices = list(jax.local_devices() if devices is None else devices)[:max(S, 1)]
    mesh = batch_mesh(devices)
    n_dev = 1 if mesh is None else mesh.size
    pad = (-S) % n_dev
    phash = packing_hash(packings)
    if pad:
        idx = np.r_[np.arange(S), np.full(pad, S - 1)]
        packings = packings.select(idx)
        config = config._replace(gamma0=tuple(np.asarray(config.gamma0)[idx].tolist()))
    if check_dt and config.integrator == "euler":
        check_time_step(packings, config.dt, config.k, config.zeta, config.skin,
                        config.dynamics, config.mass)
    cfg_json = RF.json_ready({**config._asdict(), "devices": n_dev})
    end = DR.drive(packings, config, phash=phash, cfg_json=cfg_json, checkpoint=checkpoint,
                   resume=resume, checkpoint_interval=checkpoint_interval,
                   progress=progress, capacity=capacity, mesh=mesh,
                   hook=_Unpadded(hook, S) if hook is not None else None,
                   make_chunk=lambda *a, **k: _make_chunk(*a, **k),
                   save=lambda *a, **k: save_checkpoint(*a, **k))
    scheme = SCHEMES.get("rkc" if config.integrator == "rkc" else config.dynamics,
                         config.dynamics)
    result = RF.results(end.state, end.acc, end.tracker, end.system, config, end.osc,
                        end.lp, packings, phash, meta, scheme,
                        stats=integrator_stats(end.state, config, end.osc))
    if pad:
        result = result.select(np.arange(S))
    result.attrs["devices"] = n_dev
    return result


class _Unpadded:
    """A run hook that sees only the first ``S`` samples (not the device padding)."""

    def __init__(self, hook, S):
        self.hook, self.S = hook, S

    def frame_offsets(self, cycle):
        f = getattr(self.hook, "frame_offsets", None)
        return set(f(cycle)) if f is not None and hasattr(self.hook, "frame") else set()

    def frame(self, cycle, offset, s, L, gamma):
        s, L, gamma = jax.device_get((s, L, gamma))
        self.hook.frame(cycle, offset, np.asarray(s)[:self.S], np.asarray(L)[:self.S],
                        np.asarray(gamma)[:self.S])

    def cycle_end(self, cycle, info):
        if hasattr(self.hook, "cycle_end"):
            self.hook.cycle_end(cycle, {k: np.asarray(v)[:self.S] if np.ndim(v) else v
                                        for k, v in info.items()})

    def frame_at(self, cycle, offset, state, system, n_step):
        if offset in self.frame_offsets(cycle):
            gamma = strain(offset, n_step, system.gamma0)
            self.frame(cycle, offset, state.s, system.L, gamma)
