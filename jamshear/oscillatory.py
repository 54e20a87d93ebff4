"""The batched, chunked oscillatory-shear runner (engine issue; docs/model.md §2, §4–7).

A batch of S samples (per-sample L, γ0 and diameters; common ω, Δt) advances as one
flattened system in jitted chunks of many steps (``lax.fori_loop``). Python runs only
between chunks: progress, status flags (NaN/inf, pair-list overflow), cycle-end
bookkeeping (moduli of the cycle, stroboscopic positions), trajectory samples in the
last cycles, and checkpoints. Chunk boundaries are a fixed function of the schedule,
so a resumed run performs exactly the same floating-point operations as an
uninterrupted one (bit-identical results).
"""

from __future__ import annotations

import functools
import os
import signal
import time
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jamshear import accumulate as A
from jamshear import energy as E
from jamshear import pairs as P
from jamshear.analysis import moduli as M
from jamshear.checks import ParameterError, check_range, require_x64
from jamshear.dynamics.overdamped import ListParams, System, max_eigenvalue
from jamshear import runfile as RF
from jamshear.io import Packings, load_checkpoint, packing_hash, save_checkpoint
from jamshear.runfile import RUN_UNITS, write_run  # noqa: F401  (public via jamshear.run)
from jamshear.protocol import Oscillation, check_gamma0, oscillation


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


# name -> "module:factory"; a factory(n_step, dt_eff, ListParams, config) returns a
# Stepper whose state has fields s, pairs, step (and any others it needs).
DYNAMICS = {
    "overdamped": "jamshear.dynamics.overdamped:from_config",
    "underdamped": "jamshear.dynamics.underdamped:from_config",
}

# Pair-list head-room of the time loop: every padding slot costs as much as a real pair in
# the fixed-shape pair pass (N = 1000: 41.5 µs/step at capacity 1.34 × count, 31.3 µs at
# 1.06 ×; benchmarks/README.md), and the candidate count of a packing changes only by a few
# per cent under shear, so the list is sized tightly; a rebuild that finds more pairs sets
# the overflow flag and the chunk is redone with a larger list (no pair is ever dropped).
LIST_HEADROOM = {"factor": 1.05, "quantum": 64}

SCHEMES = {
    "overdamped": "euler-fractional (docs/model.md §2)",
    "rkc": "rkc2-fractional, adaptive (docs/model.md §13, docs/integrators.md)",
    "underdamped": "SLLOD leapfrog with normal dashpot (docs/model.md §9)",
}


def stepper_factory(name: str):
    import importlib

    mod, fn = DYNAMICS[name].split(":")
    return getattr(importlib.import_module(mod), fn)


class Interrupted(Exception):
    """The run was stopped by SIGINT/SIGTERM after writing a checkpoint."""

    def __init__(self, message: str, signum: int):
        super().__init__(message)
        self.signum = signum


class RunFault(RuntimeError):
    """The dynamics blew up (NaN/inf); the last good checkpoint is kept."""


# ------------------------------------------------------------------ compiled pieces


def _make_chunk(n_step: int, dt_eff: float, lp: ListParams, config: RunConfig,
                measure: bool, mesh=None, order: str | None = None):
    """Jitted ``(state, acc, system, nsteps) -> (state, acc, finite, overflow)``.

    ``order`` is the loop order over (samples, steps): ``"steps"`` advances the whole
    batch one step at a time; ``"samples"`` advances each sample through the whole chunk
    in turn (``lax.map`` over samples around the step loop). Samples are independent
    (per-sample list rebuilds), so both give the same numbers; on a CPU ``"samples"``
    keeps one sample's ~0.1 MB of state in cache across the chunk instead of streaming
    the batch's state every step: with one thread per device (``jamshear --cpu-devices``)
    N = 1000, B = 8 takes 34.3 instead of 42.9 µs per sample-step; with XLA's default
    multi-threaded CPU device ``"steps"`` is faster (35.8 vs 53.0: the thread pool works
    across the batch), as on a GPU (``benchmarks/bench_ensemble.py --order``). Default
    (None): ``"samples"`` on CPU devices pinned to one thread
    (``intra_op_parallelism_threads=1`` in ``XLA_FLAGS``), else ``"steps"``.
    """
    if config.integrator == "rkc":
        return _make_chunk_rkc(n_step, dt_eff, lp, config, measure, mesh)
    stepper = stepper_factory(config.dynamics)(n_step, dt_eff, lp, config)
    K = config.K
    if order is None:
        platform = (mesh.devices.flat[0].platform if mesh is not None
                    else jax.default_backend())
        one_thread = "intra_op_parallelism_threads=1" in os.environ.get("XLA_FLAGS", "")
        order = "samples" if platform == "cpu" and one_thread else "steps"
    if order not in ("samples", "steps"):
        raise ParameterError(f"order={order!r} is not one of ['samples', 'steps']")

    def advance(state, acc, system: System, nsteps):
        def body(_, carry):
            state, acc = carry
            theta = (2 * jnp.pi / n_step) * jnp.mod(state.step, n_step)
            sin_k, cos_k = A.harmonic_weights(theta, K)
            per_pair = tuple(getattr(acc, f) for f in A.PER_PAIR) if measure else ()
            s_before = state.s
            state, aux, per_pair = stepper.step(state, system, per_pair)
            if measure:
                acc = acc._replace(**dict(zip(A.PER_PAIR, per_pair)))
            acc = A.update_stress(acc, aux.sigma, sin_k, cos_k, aux.diag)
            if measure:
                r_tilde = system.L[:, None, None] * s_before
                acc = A.update_trajectory(acc, r_tilde, sin_k, cos_k, aux.contact)
                gamma = system.gamma0 * jnp.sin(theta)
                pair_sigma = (aux.pair_sigma if aux.pair_sigma is not None
                              else _pair_stress(s_before, state.pairs, system, gamma))
                acc = A.update_pair_stress(acc, pair_sigma, sin_k[0], cos_k[0])
            return state, acc

        return jax.lax.fori_loop(0, nsteps, body, (state, acc))

    def by_sample(state, acc, system: System, nsteps):
        # leaves without a sample axis (the global step count) are shared, not mapped
        leaves, tree = jax.tree.flatten((state, acc, system))
        batched = [jnp.ndim(x) > 0 for x in leaves]

        def one(xs):
            it = iter(xs)
            full = [next(it)[None] if b else x for x, b in zip(leaves, batched)]
            st, ac, sy = jax.tree.unflatten(tree, full)
            out = jax.tree.leaves(advance(st, ac, sy, nsteps))
            return [x[0] if jnp.ndim(x) > 0 else x for x in out]

        out = jax.lax.map(one, [x for x, b in zip(leaves, batched) if b])
        n_out = len(jax.tree.leaves((state, acc)))
        out = [x if b else x[0] for x, b in zip(out, batched[:n_out])]
        return jax.tree.unflatten(jax.tree.structure((state, acc)), out)

    def chunk(state, acc, system: System, nsteps):
        step = by_sample if order == "samples" and state.s.shape[0] > 1 else advance
        state, acc = step(state, acc, system, nsteps)
        finite = jnp.all(jnp.isfinite(state.s))
        overflow = jnp.any(state.pairs.overflow)
        if mesh is not None:  # flags are global over the shards
            finite = jax.lax.pmin(finite.astype(jnp.int32), "batch") > 0
            overflow = jax.lax.pmax(overflow.astype(jnp.int32), "batch") > 0
        return state, acc, finite, overflow

    if mesh is None:
        return jax.jit(chunk)
    return _shard_over_batch(chunk, mesh)


def _make_chunk_rkc(n_step: int, dt_eff: float, lp: ListParams, config: RunConfig,
                    measure: bool, mesh=None):
    """The adaptive chunk: same signature as :func:`_make_chunk`'s, but ``nsteps`` is a
    phase target (grid steps of ``Δt_eff``): each sample, in turn (``lax.map``), takes its
    own RKC2 steps until it reaches the target exactly. ``finite`` is false also when a
    sample's step size collapsed (:data:`jamshear.dynamics.rkc.H_MIN`)."""
    if mesh is None:
        f = _rkc_chunk_cached(n_step, dt_eff, lp, config.atol)
        return lambda state, acc, system, nsteps: f(state, acc, system, nsteps,
                                                    jnp.asarray(measure))
    return _shard_over_batch(_rkc_chunk(n_step, dt_eff, lp, config.atol, measure, mesh),
                             mesh)


@functools.lru_cache(maxsize=16)
def _rkc_chunk_cached(n_step, dt_eff, lp, atol):
    """Runs of the same schedule, list size and tolerance share one compilation, and
    ``measure`` is an argument (the adaptive chunk compiles for ~20 s; per-sample
    values travel in its arguments)."""
    return jax.jit(_rkc_chunk(n_step, dt_eff, lp, atol, None))


def _rkc_chunk(n_step, dt_eff, lp, atol, measure, mesh=None):
    from jamshear.dynamics import rkc

    stepper = rkc.stepper(n_step, dt_eff, lp, atol)

    def chunk(state, acc, system: System, nsteps, measure_=measure):
        step = state.step

        def one(args):
            st, ac, sy = args
            st, ac, fault = stepper.advance(st._replace(step=step), ac, sy, nsteps, measure_)
            return st._replace(step=jnp.zeros((), step.dtype)), ac, fault

        per = (state._replace(step=jnp.zeros((state.s.shape[0],), step.dtype)), acc, system)
        st, acc, fault = jax.lax.map(one, per)
        state = st._replace(step=step + nsteps)
        finite = jnp.all(jnp.isfinite(state.s)) & ~jnp.any(fault)
        overflow = jnp.any(state.pairs.overflow)
        if mesh is not None:
            finite = jax.lax.pmin(finite.astype(jnp.int32), "batch") > 0
            overflow = jax.lax.pmax(overflow.astype(jnp.int32), "batch") > 0
        return state, acc, finite, overflow

    return chunk


def _factory(config: RunConfig):
    """The stepper factory of the run's dynamics and integrator."""
    if config.integrator == "rkc":
        from jamshear.dynamics import rkc

        return rkc.from_config
    return stepper_factory(config.dynamics)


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


def _pair_stress(s, pairs, system: System, gamma):
    """Per-pair spring stress ``σ_p = x y U'(r)/(r L²)`` (Eq. 6 before the pair sum), for
    dynamics whose step does not return it (``StepAux.pair_sigma`` is None)."""
    dr, r, du, _, _ = E.pair_terms(s, pairs, system.L, gamma, system.k)
    return dr[..., 0] * dr[..., 1] * du / r / system.L[:, None] ** 2


def _batch_specs(tree):
    """Leading axis of every array is the sample axis; scalars are replicated."""
    from jax.sharding import PartitionSpec

    return jax.tree.map(lambda x: PartitionSpec("batch") if jnp.ndim(x) else PartitionSpec(),
                        tree)


def _shard_over_batch(chunk, mesh):
    """Run ``chunk`` with the sample axis split over the devices of ``mesh`` (each
    device advances its own flattened sub-batch; no communication but the flags).

    The inputs are placed with the batch sharding before every call. Without that the
    first call (host or single-device inputs) and the next ones (the previous call's
    sharded outputs) have different input shardings, and ``jit`` compiled the chunk a
    second time in the second call (~1.5 s at N = 1000; in ``bench_ensemble.py`` this
    looked like a fixed cost of several ms per step)."""
    from jax.sharding import NamedSharding, PartitionSpec

    compiled = {}

    def place(tree):
        return jax.device_put(tree, jax.tree.map(lambda s: NamedSharding(mesh, s),
                                                 _batch_specs(tree)))

    def call(state, acc, system, nsteps):
        if "f" not in compiled:
            in_specs = (_batch_specs(state), _batch_specs(acc), _batch_specs(system),
                        PartitionSpec())
            out_specs = (_batch_specs(state), _batch_specs(acc), PartitionSpec(),
                         PartitionSpec())
            compiled["f"] = jax.jit(jax.shard_map(chunk, mesh=mesh, in_specs=in_specs,
                                                  out_specs=out_specs, check_vma=False))
        state, acc, system = place((state, acc, system))
        return compiled["f"](state, acc, system, place(jnp.asarray(nsteps)))

    call.compiled = compiled  # for tests: the jitted function, once built
    return call


def batch_mesh(devices=None):
    """A 1-D mesh named ``"batch"`` over ``devices`` (default: all local devices), or
    None for a single device."""
    from jax.sharding import Mesh

    devices = list(jax.local_devices() if devices is None else devices)
    if len(devices) < 2:
        return None
    return Mesh(np.array(devices), ("batch",))


def _make_observe(n_step: int, dt_eff: float, lp: ListParams, config: RunConfig):
    """σ, contacts and energy flow at the current state, as the next step measures them
    (host bookkeeping outside the loop; the stepped state is discarded). Returns a jitted
    ``observe(state, system) -> (sigma, contact, pairs, diag)``."""
    stepper = stepper_factory(config.dynamics)(n_step, dt_eff, lp, config)

    def observe(state, system):
        new, aux, _ = stepper.step(state, system, ())
        return aux.sigma, aux.contact, new.pairs, aux.diag

    return jax.jit(observe)


@jax.jit
def _energy_jit(state, system: System):
    """Potential energy at a cycle end (γ = 0)."""
    return E.energy(state.s, state.pairs, system.L, jnp.zeros_like(system.L), system.k)


# ------------------------------------------------------------------ the runner


def _boundaries(n_step: int, chunk: int, record: bool, phases: int) -> list[int]:
    """Chunk end offsets within a cycle (deterministic: resume relies on it)."""
    ends = set(range(chunk, n_step, chunk))
    if record:
        ends |= {int(round(m * n_step / phases)) for m in range(1, phases)}
    ends.add(n_step)
    return sorted(e for e in ends if 0 < e <= n_step)


def _record_offsets(n_step: int, phases: int) -> np.ndarray:
    return np.array([int(round(m * n_step / phases)) for m in range(phases)])


def _auto_chunk(S: int, N: int) -> int:
    return int(np.clip(2e7 / (S * N), 200, 200_000))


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
      devices: devices to shard the sample axis over (default: all local devices);
        the batch is padded with copies of its last sample to a multiple of their
        number and the padding is dropped from the results.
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
        (S,) the mean displacement since the previous cycle end [d0] and ``contacts``
        (S,) the number of contacts.
    Returns:
      a :class:`jamshear.RunResult` (fields, shapes and units: jamshear/result.py,
      docs/file-format.md "Run file").
    """
    require_x64()
    S = packings.n_samples
    if len(config.gamma0) != S:
        raise ParameterError(f"gamma0 has {len(config.gamma0)} values for {S} samples")
    mesh = batch_mesh(devices)
    n_dev = 1 if mesh is None else mesh.size
    pad = (-S) % n_dev
    phash = packing_hash(packings)
    if pad:
        idx = np.r_[np.arange(S), np.full(pad, S - 1)]
        packings = packings.select(idx)
        config = config._replace(gamma0=tuple(np.asarray(config.gamma0)[idx].tolist()))
    result = _run(packings, config, checkpoint=checkpoint, resume=resume,
                  checkpoint_interval=checkpoint_interval, progress=progress,
                  check_dt=check_dt, meta=meta, capacity=capacity, mesh=mesh, phash=phash,
                  hook=_Unpadded(hook, S) if hook is not None else None)
    if pad:
        result = result.select(np.arange(S))
    result.attrs["devices"] = n_dev
    return result


_SHARED_KEYS = {"trajectory/theta"}  # datasets without a sample axis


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
            self.hook.cycle_end(cycle, {k: np.asarray(v)[:self.S] for k, v in info.items()})

    def frame_at(self, cycle, offset, state, system, n_step):
        if offset in self.frame_offsets(cycle):
            gamma = system.gamma0 * np.sin(2 * np.pi * offset / n_step)
            self.frame(cycle, offset, state.s, system.L, gamma)


def _run(packings: Packings, config: RunConfig, *, checkpoint, resume, checkpoint_interval,
         progress, check_dt, meta, capacity, mesh, phash, hook=None):
    S, N = packings.n_samples, packings.n_particles
    osc: Oscillation = oscillation(config.omega, config.dt, config.cycles)
    n_step, dt_eff, K = osc.steps_per_cycle, osc.dt_eff, config.K
    if check_dt and config.integrator == "euler":
        check_time_step(packings, config.dt, config.k, config.zeta, config.skin,
                        config.dynamics, config.mass)
    system = System(
        jnp.asarray(packings.box_size), jnp.asarray(packings.diameters),
        jnp.asarray(config.gamma0), jnp.full((S,), config.k), jnp.full((S,), config.zeta),
    )
    r_cut = float(np.max(packings.diameters))
    s0 = jnp.asarray(packings.positions / packings.box_size[:, None, None])
    cfg_dict = config._asdict()
    cfg_dict["devices"] = 1 if mesh is None else mesh.size
    rec_phases = config.record_phases
    rec_first = config.cycles - config.record_cycles
    chunk = config.chunk_steps or _auto_chunk(S, N)

    cap = capacity or P.suggest_capacity(
        P.count_candidates(s0, system.L, 0.0, r_cut + config.skin, system.diameters,
                           config.skin), **LIST_HEADROOM)
    factory = _factory(config)
    if resume:
        if checkpoint is None or not Path(checkpoint).exists():
            raise ParameterError(f"--resume given but no checkpoint at {checkpoint!s}")
        arrays, cmeta = load_checkpoint(checkpoint)
        if cmeta["packing_hash"] != phash:
            raise ParameterError("resume: the checkpoint was made from a different packing file")
        if cmeta["config"] != RF.json_ready(cfg_dict):
            diff = {k: (cmeta["config"].get(k), v) for k, v in RF.json_ready(cfg_dict).items()
                    if cmeta["config"].get(k) != v}
            raise ParameterError(f"resume: parameters differ from the checkpoint: {diff}")
        lp = ListParams(r_cut, config.skin, int(cmeta["capacity"]))
        state_cls = type(jax.eval_shape(
            lambda: factory(n_step, dt_eff, lp, config).init(s0, system)))
        state, acc, tracker = RF.unpack(arrays, state_cls)
        cycle, offset = int(cmeta["cycle"]), int(cmeta["offset"])
    else:
        lp = ListParams(r_cut, config.skin, cap)
        state = factory(n_step, dt_eff, lp, config).init(s0, system)
        acc = A.init(S, N, cap, K)
        tracker = RF.Tracker(S, N, K, config.cycles, config.record_cycles, rec_phases)
        tracker.strobe[:, 0] = np.asarray(system.L[:, None, None] * s0)
        tracker.potential[:, 0] = np.asarray(_energy_jit(state, system))
        tracker.kinetic[:, 0] = 0.0  # every run starts from rest
        cycle, offset = 0, 0
        if hook is not None:
            hook.frame_at(0, 0, state, system, n_step)

    chunks: dict[tuple, Any] = {}

    def observe(state):
        key = (lp, "observe")
        if key not in chunks:
            chunks[key] = _make_observe(n_step, dt_eff, lp, config)
        return chunks[key](state, system)

    def chunk_fn(measure):
        key = (lp, measure)
        if key not in chunks:
            chunks[key] = _make_chunk(n_step, dt_eff, lp, config, measure, mesh)
        return chunks[key]

    stop = {"signal": None}

    def handler(signum, _frame):
        stop["signal"] = signum

    old_handlers = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            old_handlers[sig] = signal.signal(sig, handler)
        except ValueError:  # not the main thread
            pass

    def save(cycle_, offset_):
        if checkpoint is None:
            return
        arrays = RF.pack(state, acc, tracker)
        save_checkpoint(checkpoint, arrays, {
            "packing_hash": phash, "config": RF.json_ready(cfg_dict), "capacity": lp.capacity,
            "cycle": cycle_, "offset": offset_, "time": time.time(),
        })

    total_steps = config.cycles * n_step
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=total_steps, initial=cycle * n_step + offset, unit="step",
                   unit_scale=True, dynamic_ncols=True, desc="cycles 0/" + str(config.cycles))
    last_save = time.time()
    try:
        while cycle < config.cycles:
            measure = cycle == config.cycles - 1
            record = cycle >= rec_first
            rec_off = _record_offsets(n_step, rec_phases) if record else np.array([], int)
            if offset == 0:
                if measure:
                    _, contact, fresh, _ = observe(state)
                    state = state._replace(pairs=fresh)  # what the next step would build
                    acc = A.start_measurement(acc, system.L[:, None, None] * state.s, contact)
            if record and offset == 0:
                _record(tracker, state, system, n_step, config, observe, cycle - rec_first, 0)
            ends = _boundaries(n_step, chunk, record, rec_phases)
            if hook is not None:  # stop where the hook wants a frame
                ends = sorted(set(ends) | {o for o in hook.frame_offsets(cycle) if o > 0})
            for end in ends:
                if end <= offset:
                    continue
                before = (state, acc)
                while True:
                    state, acc, finite, overflow = chunk_fn(measure)(
                        before[0], before[1], system, end - offset)
                    if not bool(overflow):
                        break
                    # Re-allocate and redo the chunk: no pair is ever dropped.
                    state0, acc0 = before
                    counts = np.asarray(jax.device_get(state.pairs.count))
                    lp = lp._replace(capacity=max(P.suggest_capacity(counts, **LIST_HEADROOM),
                                                    lp.capacity + 256))
                    state0, acc0 = _reallocate(state0, acc0, system, lp, n_step)
                    before = (state0, acc0)
                if not bool(finite):
                    raise RunFault(
                        f"non-finite positions in cycle {cycle + 1} before step "
                        f"{cycle * n_step + end}: the dynamics blew up ("
                        + ("try a smaller dt" if config.integrator == "euler" else
                           "the adaptive step size collapsed or the state is not finite")
                        + ")"
                        + ("; the last good checkpoint is kept" if checkpoint else "")
                    )
                offset = end
                if bar is not None:
                    bar.update(end - (bar.n - cycle * n_step))
                if record and offset < n_step and offset in set(rec_off.tolist()):
                    m = int(np.nonzero(rec_off == offset)[0][0])
                    _record(tracker, state, system, n_step, config, observe, cycle - rec_first, m)
                if hook is not None:  # a cycle's end is offset 0 of the next cycle
                    hook.frame_at(*((cycle, offset) if offset < n_step else (cycle + 1, 0)),
                                  state, system, n_step)
                if stop["signal"] is not None:
                    save(cycle, offset)
                    raise Interrupted(f"stopped by signal {stop['signal']} in cycle "
                                      f"{cycle + 1}; resume with the same command and --resume",
                                      int(stop["signal"]))
                if checkpoint is not None and time.time() - last_save > checkpoint_interval:
                    save(cycle, offset)
                    last_save = time.time()
            # cycle end (γ = 0)
            Gn, Gppn = M.harmonics_from_sums(acc.sum_sin, acc.sum_cos,
                                             system.gamma0, n_step)
            tracker.G_cycle[:, cycle] = np.asarray(Gn)
            tracker.Gpp_cycle[:, cycle] = np.asarray(Gppn)
            tracker.strobe[:, cycle + 1] = np.asarray(system.L[:, None, None] * state.s)
            tracker.energy_flow[:, cycle] = np.asarray(acc.sum_diag)
            tracker.potential[:, cycle + 1] = np.asarray(_energy_jit(state, system))
            tracker.kinetic[:, cycle + 1] = np.asarray(observe(state)[3][:, 2])
            if measure:
                # close the loop: the end state is the start of the next period
                _, contact, fresh, diag = observe(state)
                acc = _carry_pairs(acc, state.pairs, fresh, N)
                state = state._replace(pairs=fresh)
                acc = acc._replace(toggles=acc.toggles + (contact != acc.prev_contact),
                                   prev_contact=contact)
            else:
                acc = A.reset_stress(acc)
            if hook is not None:
                contact = observe(state)[1]
                hook.cycle_end(cycle + 1, {
                    "G_storage": Gn[:, 0], "G_loss": Gppn[:, 0], "contacts":
                    jnp.sum(contact, axis=-1), "dr": np.mean(np.linalg.norm(
                        tracker.strobe[:, cycle + 1] - tracker.strobe[:, cycle], axis=-1),
                        axis=-1)})
            cycle, offset = cycle + 1, 0
            if bar is not None:
                bar.set_description(f"cycles {cycle}/{config.cycles}")
            if checkpoint is not None and (time.time() - last_save > checkpoint_interval
                                           or cycle == config.cycles):
                save(cycle, 0)
                last_save = time.time()
    finally:
        if bar is not None:
            bar.close()
        for sig, h in old_handlers.items():
            signal.signal(sig, h)

    scheme = SCHEMES.get("rkc" if config.integrator == "rkc" else config.dynamics,
                         config.dynamics)
    return RF.results(state, acc, tracker, system, config, osc, lp, packings, phash, meta,
                      scheme, stats=integrator_stats(state, config, osc))


def _record(tracker, state, system, n_step, config, observe, rec_cycle, m):
    r_tilde, sigma, z, step = jax.device_get(_record_values(state, system, observe))
    j = rec_cycle * config.record_phases + m
    tracker.traj[:, j] = r_tilde
    tracker.traj_sigma[:, j] = sigma
    tracker.traj_theta[j] = 2 * np.pi * (int(step) % n_step) / n_step
    tracker.contact_z[:, j] = z


def _record_values(state, system, observe):
    sigma, contact, fresh, _ = observe(state)
    return _record_jit(state, system, sigma, contact, fresh)


@jax.jit
def _record_jit(state, system, sigma, contact, fresh):
    z = E.contacts_per_particle(contact, fresh, state.s.shape[-2])
    return (system.L[:, None, None] * state.s, sigma, jnp.mean(z, axis=-1), state.step)


def _reallocate(state, acc, system, lp: ListParams, n_step):
    theta = (2 * jnp.pi / n_step) * jnp.mod(state.step, n_step)
    gamma = system.gamma0 * jnp.sin(theta)
    new = lp.build(state.s, system.diameters, system.L, gamma, jit=True)
    acc = _carry_pairs(acc, state.pairs, new, state.s.shape[-2])
    return state._replace(pairs=new), acc


def _carry_pairs(acc, old, new, n):
    """Per-pair accumulators follow their pairs from list ``old`` to list ``new``."""
    return acc._replace(**{f: P.carry_over(old, new, getattr(acc, f), n,
                                           fill=jnp.zeros((), getattr(acc, f).dtype))
                           for f in A.PER_PAIR})
