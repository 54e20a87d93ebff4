"""The engine: the one place that batches samples, shards them over devices and jits a
chunk of time steps (docs/architecture.md, "engine").

A run advances a batch of S samples (per-sample L, γ0, diameters, k, ζ in
:class:`~jamshear.dynamics.overdamped.System`; common ω, Δt) in jitted *chunks*: a chunk
takes the stepper state, the accumulators and a number of grid steps and returns them
advanced, with two status flags (all positions finite, a pair list overflowed) that the
host driver (:mod:`jamshear.driver`) reads between chunks.

Steppers reach the engine through one interface, :class:`ChunkStepper`, whose
``advance`` moves **one sample** (no batch axis) a number of grid steps ahead:

* fixed-step steppers (overdamped Euler, underdamped leapfrog) are ``(init, step)``
  pairs of one sample; :func:`fixed_step` wraps one into ``advance`` (a
  ``lax.fori_loop`` of ``step`` with the accumulator updates of docs/model.md §5–7);
* adaptive steppers (RKC2, :mod:`jamshear.dynamics.rkc`) provide ``advance`` themselves
  (each sample takes its own steps to the same phase target).

How the batch is laid out is decided here and only here (with the mechanisms of
:mod:`jamshear.batching`): the whole batch one step at a time (``order="steps"``:
``jax.vmap`` of ``advance``, fixed steps only; inside it a list rebuild stays a branch
of the samples that need it, :func:`jamshear.batching.cond`, and the pair pass runs its
samples as a ``lax.map`` on CPU or as one flat system with offset indices elsewhere,
:func:`jamshear.batching.per_sample`), or each sample through the whole chunk in turn
(``"samples"``, ``lax.map`` of ``advance``: measured faster on one-thread CPU devices,
see :func:`make_chunk`). Samples never interact (per-sample list rebuilds), so both
orders give the same numbers. Over several devices the sample axis is split with
``jax.shard_map`` (:func:`shard_over_batch`); the flags are reduced over the devices.
"""

from __future__ import annotations

import functools
import importlib
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jamshear import accumulate as A
from jamshear import batching
from jamshear import energy as E
from jamshear import pairs as P
from jamshear import protocol as PR
from jamshear.checks import ParameterError
from jamshear.dynamics import overdamped as OD
from jamshear.dynamics.overdamped import ListParams, System
from jamshear.space import to_nonaffine

# dynamics name -> "module:factory"; a factory(n_step, dt_eff, ListParams, config) returns
# a fixed-step Stepper(init, step) whose state has fields s, pairs, step (and any others
# it needs), or an adaptive Stepper(init, advance) (see ChunkStepper).
DYNAMICS = {
    "overdamped": "jamshear.dynamics.overdamped:from_config",
    "underdamped": "jamshear.dynamics.underdamped:from_config",
}
# overdamped integrators other than the dynamics' own fixed step ("euler")
INTEGRATOR_FACTORIES = {"rkc": "jamshear.dynamics.rkc:from_config"}

# Pair-list head-room of the time loop: every padding slot costs as much as a real pair in
# the fixed-shape pair pass (N = 1000: 41.5 µs/step at capacity 1.34 × count, 31.3 µs at
# 1.06 ×; benchmarks/README.md), and the candidate count of a packing changes only by a few
# per cent under shear, so the list is sized tightly; a rebuild that finds more pairs sets
# the overflow flag and the chunk is redone with a larger list (no pair is ever dropped).
LIST_HEADROOM = {"factor": 1.05, "quantum": 64}

ORDERS = ("samples", "steps")


class ChunkStepper(NamedTuple):
    """The one stepper interface of the engine (fixed and adaptive steps).

    ``init(s0 (S, N, 2), system) -> state`` builds the state of a batch at step 0 (fields
    ``s``, ``pairs``, ``step`` and the stepper's own); ``advance(state, acc, system,
    nsteps, measure) -> (state, acc, fault)`` moves **one sample** (fields without the
    batch axis; ``state.step`` is the batch's shared scalar) ``nsteps`` grid steps of
    Δt_eff ahead (``measure``: also add to the measured-cycle sums of
    :class:`~jamshear.accumulate.Accumulators`; ``fault``: a bool, true when the stepper
    gave up, e.g. a collapsed adaptive step). ``adaptive``: each sample takes its own
    steps (always run sample by sample); otherwise ``advance`` may also be vmapped
    (``order="steps"``). ``schedule``: ``(n_step, Δt_eff, atol)`` of a stepper that
    takes its schedule as data (RKC: :func:`jamshear.dynamics.rkc.shared`); its
    ``advance`` gets it as ``sched=`` (the chunk passes it as an argument, so one
    compiled chunk serves every ω and tolerance) and ``init`` has it bound
    (``functools.partial``).
    """

    init: Callable
    advance: Callable
    adaptive: bool
    schedule: tuple | None = None


def stepper_factory(name: str):
    """The factory of a fixed-step dynamics in :data:`DYNAMICS`."""
    mod, fn = DYNAMICS[name].split(":")
    return getattr(importlib.import_module(mod), fn)


def stepper_for(config):
    """The stepper factory of a run's dynamics and integrator (``config``: a
    :class:`~jamshear.oscillatory.RunConfig`)."""
    name = getattr(config, "integrator", "euler")
    if name in INTEGRATOR_FACTORIES:
        mod, fn = INTEGRATOR_FACTORIES[name].split(":")
        return getattr(importlib.import_module(mod), fn)
    return stepper_factory(config.dynamics)


def batch_step(stepper):
    """A fixed-step stepper's ``step`` (one sample) over a batch: ``step(state, system,
    per_pair=()) -> (state, aux, per_pair)`` with a leading sample axis on every field
    but ``state.step`` (``jax.vmap``, :func:`jamshear.batching.vmap_samples`)."""

    def step(state, system, per_pair=()):
        def one(tree):
            st, sy, pp = tree
            new, aux, pp = stepper.step(st, sy, pp)
            return (new,), (aux, pp)

        (new,), (aux, per_pair) = batching.vmap_samples(one, (state, system, tuple(per_pair)))
        return new, aux, per_pair

    return step


def fixed_step(stepper, n_step: int) -> ChunkStepper:
    """:class:`ChunkStepper` of a fixed-step ``(init, step)`` pair (``step`` of one sample).

    Each step n adds, at the phase ``θ_n`` before the step (docs/model.md §5–7), ``σ_n sin
    kθ_n``, ``σ_n cos kθ_n`` and the step's energy flow; with ``measure`` also the
    non-affine positions ``r̃ = L s_n`` (Fourier sums), the contact toggles and the
    per-pair stress (first harmonic). ``measure`` is a Python bool (static)."""

    def advance(state, acc, system: System, nsteps, measure: bool):
        K = acc.sum_sin.shape[-1]

        def body(_, carry):
            state, acc = carry
            step0 = state.step
            sin_k, cos_k = A.harmonic_weights(PR.phase(step0, n_step), K)
            per_pair = tuple(getattr(acc, f) for f in A.PER_PAIR) if measure else ()
            s_before = state.s
            state, aux, per_pair = stepper.step(state, system, per_pair)
            if measure:  # per-pair sums followed their pairs through a rebuild
                acc = acc._replace(**dict(zip(A.PER_PAIR, per_pair)))
            acc = A.STRESS.update(acc, aux.sigma, sin_k, cos_k, aux.diag)
            if measure:
                acc = A.POSITIONS.update(acc, to_nonaffine(s_before, system.L), sin_k, cos_k)
                acc = A.CONTACTS.update(acc, aux.contact)
                pair_sigma = (aux.pair_sigma if aux.pair_sigma is not None else pair_stress(
                    s_before, state.pairs, system, PR.strain(step0, n_step, system.gamma0)))
                acc = A.PAIR_STRESS.update(acc, pair_sigma, sin_k[0], cos_k[0])
            return state, acc

        state, acc = jax.lax.fori_loop(0, nsteps, body, (state, acc))
        return state, acc, jnp.zeros((), bool)

    return ChunkStepper(stepper.init, advance, False)


def chunk_stepper(n_step: int, dt_eff: float, lp: ListParams, config) -> ChunkStepper:
    """The :class:`ChunkStepper` of a run (``config``: a ``RunConfig``)."""
    st = stepper_for(config)(n_step, dt_eff, lp, config)
    if hasattr(st, "advance"):  # adaptive: advances one sample to a phase target itself
        sched = getattr(st, "schedule", None)
        if sched is None:
            return ChunkStepper(st.init, st.advance, True)
        init = functools.partial(st.init, sched=np.asarray(sched, np.float64))
        return ChunkStepper(init, st.advance, True, sched)
    return _fixed_step_cached(st, int(n_step))


# the stepper factories cache their Steppers, so equal runs get the equal ChunkStepper
# that the compiled chunks below are keyed on
_fixed_step_cached = functools.lru_cache(maxsize=16)(fixed_step)


def over_samples(advance, state, acc, system: System, nsteps, measure, order: str,
                 sched=None):
    """``advance`` (one sample) over the batch: each sample in turn (``"samples"``,
    :func:`jamshear.batching.map_samples`) or all together (``"steps"``,
    :func:`jamshear.batching.vmap_samples`); ``sched``: the schedule of a stepper that
    takes it as data (:class:`ChunkStepper`). Returns ``(state, acc, fault (S,))``."""
    kw = {} if sched is None else {"sched": sched}

    def one(tree):
        st, ac, sy = tree
        st, ac, fault = advance(st, ac, sy, nsteps, measure, **kw)
        return (st, ac), fault

    over = batching.map_samples if order == "samples" else batching.vmap_samples
    (state, acc), fault = over(one, (state, acc, system))
    return state, acc, fault


def _chunk_fn(cs: ChunkStepper, order: str, mesh, measure):
    """The traceable chunk ``(state, acc, system, nsteps[, measure, sched]) -> (state,
    acc, finite, overflow)``."""

    def chunk(state, acc, system: System, nsteps, measure_=measure, sched=None):
        state, acc, fault = over_samples(cs.advance, state, acc, system, nsteps, measure_,
                                         "samples" if cs.adaptive else order, sched)
        finite = jnp.all(jnp.isfinite(state.s)) & ~jnp.any(fault)
        overflow = jnp.any(state.pairs.overflow)
        if mesh is not None:  # flags are global over the shards
            finite = jax.lax.pmin(finite.astype(jnp.int32), "batch") > 0
            overflow = jax.lax.pmax(overflow.astype(jnp.int32), "batch") > 0
        return state, acc, finite, overflow

    return chunk


@functools.lru_cache(maxsize=16)
def _jit_adaptive(advance, mesh=None):
    """Adaptive steppers compile for long (3–5 s at N = 256–1000): runs of the same list
    size share one compilation (the stepper factory caches ``advance``; a stepper
    that takes its schedule as data, RKC, shares it over every ω and tolerance too), and
    ``measure`` is an argument (per-sample values travel in the arguments), so the
    measured last cycle runs the program of the others, on one device and sharded alike
    (sharded, it had compiled a second program for it: ~4 s of a cold ``jamshear run``
    at N = 1000). Keyed on ``advance`` alone: ``init`` and the schedule are not part of
    the program."""
    chunk = _chunk_fn(ChunkStepper(None, advance, True), "samples", mesh, None)
    return jax.jit(chunk) if mesh is None else shard_over_batch(chunk, mesh)


def make_chunk(n_step: int, dt_eff: float, lp: ListParams, config, measure: bool,
               mesh=None, order: str | None = None):
    """Jitted ``chunk(state, acc, system, nsteps) -> (state, acc, finite, overflow)``.

    Args:
      n_step, dt_eff: the schedule (steps per cycle, time step [τ0]);
        lp: pair-list parameters (static: part of the program).
      config: a ``RunConfig`` (its dynamics and integrator choose the stepper).
      measure: add to the measured-cycle sums (the last cycle).
      mesh: :func:`batch_mesh` to shard the sample axis over, or None.
      order: loop order over (samples, steps) for fixed-step steppers: ``"steps"``
        advances the whole batch one step at a time; ``"samples"`` advances each sample
        through the whole chunk in turn (``lax.map`` over samples around the step loop).
        Both give the same numbers; on a CPU ``"samples"`` keeps one sample's ~0.1 MB
        of state in cache across the chunk instead of streaming the batch's state every
        step: with one thread per device (``jamshear --cpu-devices``) N = 1000, B = 8
        takes 34.3 instead of 42.9 µs per sample-step; with XLA's default multi-threaded
        CPU device ``"steps"`` is faster (35.8 vs 53.0: the thread pool works across the
        batch), as on a GPU (``benchmarks/bench_ensemble.py --order``). Default:
        :func:`jamshear.batching.default_order`. Adaptive steppers always run sample by sample, and
        ``finite`` is false also when a sample's step size collapsed.
    ``state``/``acc``: the stepper's state and :class:`~jamshear.accumulate.Accumulators`
    with a leading sample axis S; ``nsteps``: grid steps of Δt_eff (for an adaptive
    stepper, the phase target).
    """
    cs = chunk_stepper(n_step, dt_eff, lp, config)
    if order is None:
        order = batching.default_order(mesh)
    if order not in ORDERS:
        raise ParameterError(f"order={order!r} is not one of {list(ORDERS)}")
    if cs.adaptive:
        f = _jit_adaptive(cs.advance, mesh)
        extra = (np.asarray(bool(measure)),)
        if cs.schedule is not None:
            extra += (np.asarray(cs.schedule, np.float64),)

        def chunk(state, acc, system, nsteps):
            return f(state, acc, system, nsteps, *extra)

        if mesh is not None:
            chunk.compiled = f.compiled
        return chunk
    return _jit_chunk(cs, order, mesh, bool(measure))


@functools.lru_cache(maxsize=32)
def _jit_chunk(cs: ChunkStepper, order: str, mesh, measure: bool):
    """The jitted (or sharded) chunk, one per (stepper, order, mesh, measure): a second
    run of the same schedule, list size and batch shape in a process (a notebook cell run
    again, a sweep's next point) reuses the compiled program instead of compiling it
    again (jit keys its cache on the function object)."""
    chunk = _chunk_fn(cs, order, mesh, measure)
    if mesh is None:
        return jax.jit(chunk)
    return shard_over_batch(chunk, mesh)


# ------------------------------------------------------------------ devices


def _batch_specs(tree):
    """Leading axis of every array is the sample axis; scalars are replicated."""
    from jax.sharding import PartitionSpec

    return jax.tree.map(lambda x: PartitionSpec("batch") if jnp.ndim(x) else PartitionSpec(),
                        tree)


def shard_over_batch(chunk, mesh):
    """Run ``chunk`` with the sample axis split over the devices of ``mesh`` (each
    device advances its own sub-batch; no communication but the flags).

    Arguments after ``nsteps`` (an adaptive chunk's ``measure`` flag and schedule) are
    replicated.
    The inputs are placed with the batch sharding before every call. Without that the
    first call (host or single-device inputs) and the next ones (the previous call's
    sharded outputs) have different input shardings, and ``jit`` compiled the chunk a
    second time in the second call (~1.5 s at N = 1000; in ``bench_ensemble.py`` this
    looked like a fixed cost of several ms per step). Only the arrays that are not yet
    placed so are moved: the previous chunk's outputs already are, and a
    ``jax.device_put`` of an array already placed costs ~30 µs (2 host devices), ~1 ms
    for the ~30 arrays of a chunk's state."""
    from jax.sharding import NamedSharding, PartitionSpec

    compiled = {}
    batch, repl = NamedSharding(mesh, PartitionSpec("batch")), NamedSharding(mesh, PartitionSpec())

    def place(tree, replicated=False):
        def one(x):
            want = batch if np.ndim(x) and not replicated else repl
            if isinstance(x, jax.Array) and x.sharding == want:
                return x
            return jax.device_put(x, want)

        return jax.tree.map(one, tree)

    def call(state, acc, system, nsteps, *extra):
        if "f" not in compiled:
            in_specs = (_batch_specs(state), _batch_specs(acc), _batch_specs(system),
                        PartitionSpec()) + (PartitionSpec(),) * len(extra)
            out_specs = (_batch_specs(state), _batch_specs(acc), PartitionSpec(),
                         PartitionSpec())
            compiled["f"] = jax.jit(jax.shard_map(chunk, mesh=mesh, in_specs=in_specs,
                                                  out_specs=out_specs, check_vma=False))
        state, acc, system = place((state, acc, system))
        return compiled["f"](state, acc, system,
                             *place((np.asarray(nsteps),) + extra, replicated=True))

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


# an adaptive grid step costs 1/14–1/85 of an Euler step at ω = 1e-4…1e-5 (about one at
# ω = 1e-2, where a cycle is one chunk anyway): its chunks span this many more grid steps
ADAPTIVE_CHUNK_FACTOR = 16


def auto_chunk(S: int, N: int, adaptive: bool = False) -> int:
    """Grid steps per chunk when the run does not fix them: ~2e7 particle-steps, in
    [200, 200 000] (~0.6 s of Euler at N = 1000, one core: the host reads the flags,
    signals and checkpoints between chunks); ``adaptive`` (a
    :class:`ChunkStepper` that takes its own steps): :data:`ADAPTIVE_CHUNK_FACTOR` × that. A chunk end is
    a phase target that the adaptive steps are clipped to, with a force evaluation to
    restart from and a host round trip (63 a cycle at ω = 1e-4, N = 1000 before; one
    chunk per cycle instead measured −1 to +3 % of an RKC run's time, within the noise)."""
    f = ADAPTIVE_CHUNK_FACTOR if adaptive else 1
    return int(np.clip(f * 2e7 / (S * N), 200, f * 200_000))


# ------------------------------------------------------------------ between chunks


def make_observe(n_step: int, dt_eff: float, lp: ListParams, config):
    """σ, contacts and energy flow at the current state, as the next step measures them
    (host bookkeeping outside the loop). Returns
    ``observe(state, system) -> (sigma (S,), contact (S, P), pairs, diag (S, 3))``.

    Overdamped runs (Euler and RKC): :func:`observe_overdamped`, one program that takes
    the schedule as data and also builds the steppers' first lists, so neither a new ω
    nor a new integrator compiles it (and its list build) again. Other dynamics: one
    step of the stepper, whose state is discarded, jitted once per stepper (the
    factories cache theirs)."""
    if config.dynamics == "overdamped":
        return functools.partial(observe_overdamped, lp=lp, n_step=float(n_step))
    return _jit_observe(stepper_factory(config.dynamics)(n_step, dt_eff, lp, config))


def observe_overdamped(state, system: System, *, lp: ListParams, n_step: float):
    """What the next overdamped step measures at ``state`` (batch ``S``), without the
    step (:func:`jamshear.dynamics.overdamped.measure_state`: the list rebuilt for the
    samples that fail the rebuild test, σ(θ_n) and the contacts), with ``diag`` zeros
    (the overdamped state has no kinetic energy). The schedule is data, and the program
    is the one that builds the steppers' first lists."""
    sigma, contact, pairs, _ = OD.measure_state(state.s, state.pairs, system, state.step,
                                                np.float64(n_step), lp=lp)
    return sigma, contact, pairs, np.zeros(sigma.shape + (3,))


@functools.lru_cache(maxsize=16)
def _jit_observe(stepper):
    step = batch_step(stepper)

    def observe(state, system):
        new, aux, _ = step(state, system, ())
        return aux.sigma, aux.contact, new.pairs, aux.diag

    return jax.jit(observe)


@jax.jit
def cycle_end_energy(state, system: System):
    """Potential energy ``(S,)`` at a cycle end (γ = 0) [k d0²]."""
    return E.energy(state.s, state.pairs, system.L, jnp.zeros_like(system.L), system.k)


@functools.partial(jax.jit, static_argnums=5)
def record_values(state, system: System, sigma, contact, fresh, n_step: int):
    """What a recorded phase keeps: ``(r̃ = L s (S, N, 2), σ (S,), mean contacts per
    particle (S,), phase θ ())``."""
    z = E.contacts_per_particle(contact, fresh, state.s.shape[-2])
    return (to_nonaffine(state.s, system.L), sigma, jnp.mean(z, axis=-1),
            PR.phase(state.step, n_step))


def reallocate(state, acc, system: System, lp: ListParams, n_step: int):
    """The pair lists rebuilt with ``lp.capacity`` at the state's strain (after an
    overflow); per-pair accumulators follow their pairs."""
    gamma = PR.strain(state.step, n_step, system.gamma0)
    new = lp.build(state.s, system.diameters, system.L, gamma, jit=True)
    acc = carry_pairs(acc, state.pairs, new, state.s.shape[-2])
    return state._replace(pairs=new), acc


@functools.partial(jax.jit, static_argnums=3)
def carry_pairs(acc, old, new, n):
    """Per-pair accumulators follow their pairs from list ``old`` to list ``new`` (one
    program: eager, its sorts and searches were ~25 small compilations per run)."""
    return acc._replace(**{f: P.carry_over(old, new, getattr(acc, f), n,
                                           fill=jnp.zeros((), getattr(acc, f).dtype))
                           for f in A.PER_PAIR})


@functools.partial(jax.jit, static_argnums=4)
def close_contact_loop(acc, old, fresh, contact, n):
    """The measured cycle's end: the per-pair sums follow their pairs to the list
    ``fresh`` that the next step would build, and the contact changes of the step into
    the end state (``contact`` (S, P) on ``fresh``) are counted, closing the loop."""
    acc = carry_pairs(acc, old, fresh, n)
    return acc._replace(toggles=acc.toggles + (contact != acc.prev_contact),
                        prev_contact=contact)


# a cycle's (G'_k, G''_k) from its stress sums, one program (n_step static)
cycle_moduli = jax.jit(A.STRESS.finalize, static_argnums=2)


def pair_stress(s, pairs, system: System, gamma):
    """Per-pair spring stress ``σ_p = x y U'(r)/(r L²)`` (Eq. 6 before the pair sum), for
    dynamics whose step does not return it (``StepAux.pair_sigma`` is None)."""
    dr, r, du, _, _ = E.pair_terms(s, pairs, system.L, gamma, system.k)
    return dr[..., 0] * dr[..., 1] * du / r / system.L[..., None] ** 2
