"""Overdamped Euler dynamics in fractional coordinates (docs/model.md §2, paper Eq. 1).

``ζ (dr_i/dt − γ̇ y_i e_x) = F_i`` becomes, with ``r = B(γ) s``, ``ζ B ds/dt = F(B s)``,
integrated with the explicit Euler step

    s_{n+1} = s_n + Δt_eff B(γ_n)⁻¹ F(B(γ_n) s_n) / ζ,     γ_n = γ0 sin θ_n.

The affine motion is carried exactly by the box, so the scheme differs from the paper's
real-coordinate Euler scheme only at O(Δt) (≈ 3e-5 relative in G' at ω = 1e-2, docs/model.md §2)
and gives no spurious drift when particles cross the y boundary. ``s`` is never
wrapped: ``L s`` is the unwrapped non-affine trajectory.
"""

from __future__ import annotations

from functools import lru_cache, partial
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jamshear import batching
from jamshear import energy as E
from jamshear import pairs as P
from jamshear import protocol as PR

Array = jnp.ndarray


class System(NamedTuple):
    """Per-sample constants of a batch (leading axis B; one sample: no axis)."""

    L: Array  # (B,) box side [d0]
    diameters: Array  # (B, N) [d0]
    gamma0: Array  # (B,) strain amplitude
    k: Array  # (B,) spring constant [k]
    zeta: Array  # (B,) drag coefficient [ζ]


class ListParams(NamedTuple):
    """Static pair-list parameters (hashable: part of the compiled program)."""

    r_cut: float  # largest contact distance max d_ij [d0]
    skin: float  # list skin [d0]
    capacity: int  # pairs per sample

    def build(self, s, diameters, L, gamma, jit: bool = False) -> P.PairList:
        """The time loops' half pair list: each pair within ``d_ij + skin``
        (:func:`jamshear.pairs.build` with ``skin=``); ``jit=True`` from host code."""
        build = P.build if jit else P.build_fn
        return build(s, diameters, L, gamma, self.r_cut + self.skin, self.capacity, self.skin)


class OverdampedState(NamedTuple):
    """One sample's state (a batch: a leading axis B on every field but ``step``)."""

    s: Array  # (N, 2) fractional coordinates, unwrapped
    pairs: P.PairList  # half pair list built at (pairs.s_ref, pairs.gamma_ref)
    step: Array  # () int64, global step count n (θ_n = 2π (n mod n_step)/n_step), shared


class StepAux(NamedTuple):
    """What one step of one sample measured at the state *before* it (time t_n); over a
    batch every field has a leading axis B."""

    sigma: Array  # () shear stress σ(θ_n), Eq. 6 [k]
    contact: Array  # (P,) bool, pairs in contact at t_n
    rebuilt: Array  # () bool, the pair list was rebuilt at this step
    diag: Array  # (3,) energy flow of the step: (work by the strain σL²Δγ,
    #              dissipated energy, kinetic energy at t_n) [k d0²]
    pair_sigma: Array | None = None  # (P,) per-pair stress σ_p at t_n (Σ_p σ_p = σ),
    #              where the dynamics computes it on the way (None: not provided)


class Stepper(NamedTuple):
    """A fixed-step stepper: ``init(s, system, step=0) -> state`` (one sample ``s (N, 2)``,
    or a batch ``(B, N, 2)``: the list builder maps over samples) and ``step(state,
    system, per_pair=()) -> (state, StepAux, per_pair)`` of **one sample** (no batch
    axis; the engine runs it over a batch, :func:`jamshear.engine.batch_step`)."""

    init: Callable[..., OverdampedState]
    step: Callable[..., tuple]


# the plain reference pair pass (one home: jamshear.energy); the stepper uses the equal
# but faster jamshear.energy.pair_pass_complex, checked against it in tests
pair_pass = E.pair_pass


def _build_branch(lp: ListParams):
    def build(ops):
        old, extra, s, diameters, L, gamma = ops
        new = lp.build(s, diameters, L, gamma)
        new = new._replace(overflow=new.overflow | old.overflow)
        n = s.shape[-2]
        return new, tuple(P.carry_over(old, new, v, n, fill=jnp.zeros((), v.dtype))
                          for v in extra)
    return build


def rebuild_if_needed(pairs: P.PairList, s, diameters, L, gamma, lp: ListParams,
                      per_pair=()):
    """One sample (``s (N, 2)``, pairs ``(P,)``, scalars ``L, γ``): the pair list rebuilt
    at ``s`` when it fails the shear-aware bound (:func:`jamshear.pairs.needs_rebuild`);
    per-pair arrays in ``per_pair`` follow their pairs (:func:`jamshear.pairs.carry_over`).

    The branch is :func:`jamshear.batching.cond`: over a batch (the engine's ``vmap``)
    only the samples that need a build pay for it (a dense build costs ~5 ms at
    N = 1000, ~150 steps, and in a batch of plastic samples some sample needs one every
    few hundred steps), and a sample's trajectory does not depend on which other samples
    share its batch (or its device). Returns ``(pairs, per_pair, rebuilt)``.
    """
    need = P.needs_rebuild(pairs, s, L, gamma, lp.r_cut, lp.skin)
    ops = (pairs, tuple(per_pair), s, diameters, jnp.asarray(L, s.dtype),
           jnp.asarray(gamma, s.dtype))
    pairs, per_pair = batching.cond(need, _build_branch(lp), lambda o: (o[0], o[1]), ops)
    return pairs, per_pair, need


@partial(jax.jit, static_argnames="lp")
def measure_state(s, pairs: P.PairList, system: System, step, n_step, *, lp: ListParams):
    """What the next Euler step measures at a state, without the step: the pair list
    rebuilt for the samples that fail the shear-aware bound (:func:`rebuild_if_needed`),
    then σ(θ_n) (Eq. 6) and the contacts at ``γ = γ0 sin θ_n`` of grid position ``step``.
    ``s (..., N, 2)``, ``pairs`` and ``system`` with the same leading axes; ``n_step`` is
    data (``float64``), so one program serves every schedule. Returns ``(σ (...),
    contact (..., P), pairs, γ (...))``.

    One program per list size for the steppers' ``init`` (given :func:`unbuilt_list`)
    and the engine's chunk-end observer: each program that inlines a list build compiles
    it again (1.4–2.8 s on one core at N = 256–1000; docs/architecture.md, engine.py)."""
    gamma = PR.strain(step, n_step, system.gamma0)
    pairs, _, _ = maybe_rebuild(pairs, s, system, gamma, lp)
    _, sigma, contact, _ = E.pair_pass_complex(s, pairs, system.L, gamma, system.k)
    return sigma, contact, pairs, gamma


def unbuilt_list(s, capacity: int) -> P.PairList:
    """A placeholder list for ``s (..., N, 2)`` that fails the rebuild test everywhere
    (its build strain is 1e30), so that :func:`measure_state` builds the real one; the
    fields have the dtypes of a built list (one compiled program for both)."""
    batch = s.shape[:-2]
    zi = np.zeros(batch + (capacity,), np.int32)  # NumPy: no eager device operations
    return P.PairList(zi, zi, np.zeros(batch + (capacity,), bool),
                      np.zeros(batch + (capacity,), s.dtype), s,
                      np.full(batch, 1e30, s.dtype), np.zeros(batch, np.int32),
                      np.zeros(batch, bool))


def as_step(step):
    """A grid position as an int64 array (NumPy for a number: no eager device operation)."""
    return step.astype(jnp.int64) if isinstance(step, jax.Array) else np.int64(step)


def initial_list(s, system: System, step, n_step, lp: ListParams):
    """The list of the steppers' ``init``: :func:`measure_state` from
    :func:`unbuilt_list` (``step``: an int64 array, ``n_step`` a number or float64
    array). Returns ``(pairs, γ)``."""
    if not isinstance(n_step, jax.Array):
        n_step = np.float64(n_step)
    _, _, pairs, gamma = measure_state(s, unbuilt_list(s, lp.capacity), system, step,
                                       n_step, lp=lp)
    return pairs, gamma


def maybe_rebuild(pairs: P.PairList, s, system: System, gamma, lp: ListParams,
                  per_pair=()):
    """:func:`rebuild_if_needed` over any leading batch axes of ``s (..., N, 2)`` (the
    minimisers of :mod:`jamshear.aqs`; ``system`` and ``γ`` broadcast to them). Returns
    ``(pairs, per_pair, rebuilt)``, ``rebuilt`` true when any sample was rebuilt."""
    batch = s.shape[:-2]
    diameters = jnp.broadcast_to(system.diameters, s.shape[:-1])
    L = jnp.broadcast_to(jnp.asarray(system.L, s.dtype), batch)
    gamma = jnp.broadcast_to(jnp.asarray(gamma, s.dtype), batch)
    pairs, per_pair, need = batching.vmap_over_batch(
        lambda a: rebuild_if_needed(a[0], a[2], a[3], a[4], a[5], lp, a[1]),
        (pairs, tuple(per_pair), s, diameters, L, gamma), batch)
    return pairs, per_pair, jnp.any(need)


def overdamped(n_step: int, dt_eff: float, lp: ListParams) -> Stepper:
    """Euler stepper of ``ζ B ds/dt = F(B s)`` with the strain ``γ_n = γ0 sin θ_n``.

    Args:
      n_step: steps per cycle; dt_eff: time step [τ0]; lp: pair-list parameters.
    Returns :class:`Stepper` (``step`` of one sample).
    """

    def init(s, system: System, step=0) -> OverdampedState:
        s = jnp.asarray(s)
        step = as_step(step)
        # the list from the program of the chunk-end observer (one build compiled for
        # both, not one inlined here too: measure_state)
        return OverdampedState(s, initial_list(s, system, step, n_step, lp)[0], step)

    def step(state: OverdampedState, system: System, per_pair=()):
        gamma = PR.strain(state.step, n_step, system.gamma0)
        pairs, per_pair, rebuilt = rebuild_if_needed(state.pairs, state.s, system.diameters,
                                                     system.L, gamma, lp, per_pair)
        fz, sigma, contact, pair_sigma = E.pair_pass_complex(state.s, pairs, system.L,
                                                             gamma, system.k)
        force = jnp.stack([fz.real, fz.imag], axis=-1)
        v = E.fractional_velocity(force, system.L, gamma, system.zeta)
        s = state.s + dt_eff * v
        new = OverdampedState(s, pairs, state.step + 1)
        work = sigma * system.L**2 * PR.strain_increment(state.step, n_step, system.gamma0)
        # ζ |ṙ_na|² Δt with the non-affine velocity ṙ_na = B ds/dt = F/ζ
        # (|F_i|² from the complex force: the (N, 2) copy above then has one consumer
        # and is fused into the update instead of being materialised)
        dissipated = dt_eff * jnp.sum(fz.real**2 + fz.imag**2, axis=-1) / system.zeta
        diag = jnp.stack([work, dissipated, jnp.zeros_like(work)], axis=-1)
        return new, StepAux(sigma, contact, rebuilt, diag, pair_sigma), per_pair

    return Stepper(init, step)


@lru_cache(maxsize=16)
def _cached(n_step: int, dt_eff: float, lp: ListParams) -> Stepper:
    return overdamped(n_step, dt_eff, lp)


def from_config(n_step: int, dt_eff: float, lp: ListParams, config) -> Stepper:
    """Factory used by :func:`jamshear.oscillatory.run` (``config`` is a ``RunConfig``).
    One :class:`Stepper` per (schedule, list parameters): the engine keys its compiled
    chunks on it, so a second run of the same shapes is not compiled again."""
    del config  # ζ and k travel per sample in System
    return _cached(int(n_step), float(dt_eff), lp)


@partial(jax.jit, static_argnames="iters")
def max_eigenvalue(s, pairs: P.PairList, L, k=1.0, iters: int = 200):
    """Spectral radius of the Hessian at γ = 0 by power iteration on Hessian–vector
    products of the real-coordinate energy, one sample ``(N, 2)``; used to refuse
    time steps beyond the Euler stability limit ``Δt < 2ζ/λ_max``. (Jitted: the samples
    of a packing file share one compilation — unjitted, the power-iteration loop was
    compiled anew for every sample, ~0.35 s each at N = 1000.)"""
    def grad_r(r):
        return jax.grad(lambda x: E.energy(x / L, pairs, L, 0.0, k))(r)

    r0 = s * L

    def hvp(v):
        return jax.jvp(grad_r, (r0,), (v,))[1]

    v = jax.random.normal(jax.random.PRNGKey(0), r0.shape, r0.dtype)
    v = v - jnp.mean(v, axis=0)

    def body(_, v):
        w = hvp(v)
        return w / jnp.linalg.norm(w)

    v = jax.lax.fori_loop(0, iters, body, v / jnp.linalg.norm(v))
    # power iteration converges to the eigenvalue of largest magnitude; it is negative
    # for an unrelaxed (unstable) configuration, whose |λ| still bounds the spectrum
    return jnp.abs(jnp.vdot(v, hvp(v)))
