"""Streaming accumulators of the oscillatory run (docs/model.md §5–7): nothing grows with steps.

Every cycle: ``Σ_n σ(θ_n) sin kθ_n`` and ``Σ_n σ(θ_n) cos kθ_n`` for k = 1..K over the
cycle's ``n_step`` uniform phases (rectangle rule, spectrally accurate for periodic
integrands), turned into G'_k, G''_k by
:func:`jamshear.analysis.moduli.harmonics_from_sums` at the cycle end.

Measured cycle (the last): the non-affine trajectory relative to the cycle start,
``d_i(θ_n) = r̃_i(θ_n) − r̃_i(0) = L (s_n − s_0)`` (small, so the sums lose no digits),
summed plain and weighted with ``sin kθ_n``, ``cos kθ_n``
(:func:`jamshear.analysis.fourier.coefficients_from_sums` adds ``r̃_i(0)`` back to R), and
the per-pair count of contact changes (for N_cc).

Variable steps (the adaptive integrator, :mod:`jamshear.dynamics.rkc`): the same sums
by the three-point rule of :func:`jamshear.dynamics.rkc.three_point`, each of its
points added with its weight ``h α / Δt_eff`` (``*_weighted`` below); the Euler path
above is unchanged.

Named accumulators (:class:`Accumulator`, ``(init, update, finalize)`` per sample):
:data:`STRESS` (σ harmonics and energy flow → G'_k, G''_k of a cycle), :data:`POSITIONS`
(Fourier sums → R, a⁽ⁿ⁾, b⁽ⁿ⁾), :data:`CONTACTS` (toggles → N_cc) and
:data:`PAIR_STRESS` (→ per-pair G'_p, G''_p). Their fields together make one
:class:`Accumulators` pytree (what the engine carries and checkpoints); the update
functions take one sample or any leading batch axes.
"""

from __future__ import annotations

import functools
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

from jamshear.analysis import fourier as F
from jamshear.analysis import moduli as M

Array = jnp.ndarray


class Accumulators(NamedTuple):
    sum_sin: Array  # (B, K) Σ σ sin kθ over the current cycle [k]
    sum_cos: Array  # (B, K) Σ σ cos kθ [k]
    sum_diag: Array  # (B, 3) Σ over the cycle of StepAux.diag [k d0²]
    r_start: Array  # (B, N, 2) r̃ at the start of the measured cycle [d0]
    sum_r: Array  # (B, N, 2) Σ (r̃ − r̃_start) [d0]
    sum_r_sin: Array  # (B, K, N, 2) Σ (r̃ − r̃_start) sin kθ [d0]
    sum_r_cos: Array  # (B, K, N, 2) Σ (r̃ − r̃_start) cos kθ [d0]
    prev_contact: Array  # (B, P) bool, contact state at the previous step
    toggles: Array  # (B, P) int32, contact changes of each pair in the measured cycle
    pair_sin: Array  # (B, P) Σ σ_p sin θ over the measured cycle, σ_p = x y U'/(r L²) [k]
    pair_cos: Array  # (B, P) Σ σ_p cos θ [k]


def init_one(n: int, capacity: int, K: int, dtype=jnp.float64) -> Accumulators:
    """Zeroed sums of one sample (no batch axis): each named accumulator's ``init``."""
    fields = {}
    for a in ACCUMULATORS:
        fields.update(zip(a.fields, a.init(n, capacity, K, dtype)))
    return Accumulators(**fields)


@functools.partial(jax.jit, static_argnames=("batch", "n", "capacity", "K", "dtype"))
def init(batch: int, n: int, capacity: int, K: int, dtype=jnp.float64) -> Accumulators:
    """Zeroed sums of a batch: :func:`init_one` with a leading axis ``batch`` (one
    program, not an eager zeros per field)."""
    return jax.tree.map(lambda x: jnp.zeros((batch,) + x.shape, x.dtype),
                        init_one(n, capacity, K, dtype))


def harmonic_weights(theta, K: int):
    """``(sin kθ, cos kθ)`` for k = 1..K, each ``(K,)``."""
    # integer k times θ keeps θ's precision (a float32 arange would demote a weakly
    # typed float64 θ to float32 and cost ~1e-8 in the higher harmonics)
    kt = jnp.arange(1, K + 1) * theta
    return jnp.sin(kt), jnp.cos(kt)


def update_stress(acc: Accumulators, sigma, sin_k, cos_k, diag) -> Accumulators:
    """Add one phase of ``σ (...)`` to the harmonic sums and the step's energy flow
    ``diag (..., 3)`` (one sample: no leading axes; a batch: ``(B,)``)."""
    return acc._replace(
        sum_sin=acc.sum_sin + sigma[..., None] * sin_k,
        sum_cos=acc.sum_cos + sigma[..., None] * cos_k,
        sum_diag=acc.sum_diag + diag,
    )


def update_positions(acc: Accumulators, r_tilde, sin_k, cos_k) -> Accumulators:
    """Add one phase of the non-affine positions ``r̃ (..., N, 2)`` to the measured-cycle
    Fourier sums (relative to ``r_start``)."""
    d = r_tilde - acc.r_start
    dk = jnp.expand_dims(d, -3)
    return acc._replace(
        sum_r=acc.sum_r + d,
        sum_r_sin=acc.sum_r_sin + sin_k[:, None, None] * dk,
        sum_r_cos=acc.sum_r_cos + cos_k[:, None, None] * dk,
    )


def update_contacts(acc: Accumulators, contact) -> Accumulators:
    """Count the pairs whose contact state ``(..., P)`` changed since the last phase."""
    return acc._replace(
        prev_contact=contact,
        toggles=acc.toggles + (contact != acc.prev_contact).astype(jnp.int32),
    )


def update_trajectory(acc: Accumulators, r_tilde, sin_k, cos_k, contact) -> Accumulators:
    """:func:`update_positions` and :func:`update_contacts` of one phase: ``r̃ (..., N,
    2)``, contact state ``(..., P)``."""
    return update_contacts(update_positions(acc, r_tilde, sin_k, cos_k), contact)


def update_pair_stress(acc: Accumulators, sigma_pair, sin_1, cos_1) -> Accumulators:
    """Add one phase of the per-pair stress ``σ_p (B, P)`` (first harmonic only)."""
    return acc._replace(pair_sin=acc.pair_sin + sigma_pair * sin_1,
                        pair_cos=acc.pair_cos + sigma_pair * cos_1)


def update_stress_weighted(acc: Accumulators, sigma, sin_k, cos_k, weight) -> Accumulators:
    """Add ``weight · σ`` at one phase to the harmonic sums (variable steps: the
    quadrature adds each of its points with ``weight = h α / Δt_eff``, in units of the
    phase grid so that :func:`jamshear.analysis.moduli.harmonics_from_sums` applies).
    Shapes: ``σ (...)``, ``sin_k, cos_k (K,)``, ``weight`` broadcastable to ``σ``."""
    ws = jnp.asarray(weight * sigma)[..., None]
    return acc._replace(sum_sin=acc.sum_sin + ws * sin_k, sum_cos=acc.sum_cos + ws * cos_k)


def update_trajectory_weighted(acc: Accumulators, r_tilde, sin_k, cos_k, weight
                               ) -> Accumulators:
    """Add ``weight · (r̃ − r̃_start)`` at one phase to the trajectory sums (contacts are
    counted separately on variable steps). Shapes: ``r̃ (..., N, 2)``, ``sin_k (K,)``."""
    d = weight * (r_tilde - acc.r_start)
    dk = jnp.expand_dims(d, -3)
    return acc._replace(
        sum_r=acc.sum_r + d,
        sum_r_sin=acc.sum_r_sin + sin_k[:, None, None] * dk,
        sum_r_cos=acc.sum_r_cos + cos_k[:, None, None] * dk,
    )


PER_PAIR = ("prev_contact", "toggles", "pair_sin", "pair_cos")  # follow pairs on rebuilds


@jax.jit
def reset_stress(acc: Accumulators) -> Accumulators:
    return acc._replace(sum_sin=jnp.zeros_like(acc.sum_sin),
                        sum_cos=jnp.zeros_like(acc.sum_cos),
                        sum_diag=jnp.zeros_like(acc.sum_diag))


@jax.jit
def start_measurement(acc: Accumulators, r_tilde, contact) -> Accumulators:
    """Zero the measured-cycle sums at the cycle start ``r̃ (B, N, 2)``."""
    return acc._replace(
        r_start=r_tilde, sum_r=jnp.zeros_like(acc.sum_r),
        sum_r_sin=jnp.zeros_like(acc.sum_r_sin), sum_r_cos=jnp.zeros_like(acc.sum_r_cos),
        prev_contact=contact, toggles=jnp.zeros_like(acc.toggles),
        pair_sin=jnp.zeros_like(acc.pair_sin), pair_cos=jnp.zeros_like(acc.pair_cos),
    )


# ------------------------------------------------------------------ named accumulators


class Accumulator(NamedTuple):
    """A named streaming sum of the run, per sample: ``init(n, capacity, K, dtype)`` its
    zeroed fields ``fields`` of :class:`Accumulators` (no batch axis), ``update(acc, ...)``
    adds one phase, ``finalize(acc, gamma0, n_step)`` gives the observable (any leading
    batch axes)."""

    name: str
    fields: tuple
    init: Callable
    update: Callable
    finalize: Callable


def _stress_init(n, capacity, K, dtype):
    del n, capacity
    return jnp.zeros((K,), dtype), jnp.zeros((K,), dtype), jnp.zeros((3,), dtype)


def _stress_finalize(acc, gamma0, n_step):
    """``(G'_k, G''_k)`` of the cycle, ``(..., K)`` [k] (Eqs. 4, 5)."""
    return M.harmonics_from_sums(acc.sum_sin, acc.sum_cos, gamma0, n_step)


def _positions_init(n, capacity, K, dtype):
    del capacity
    return (jnp.zeros((n, 2), dtype), jnp.zeros((n, 2), dtype), jnp.zeros((K, n, 2), dtype),
            jnp.zeros((K, n, 2), dtype))


def _positions_finalize(acc, gamma0, n_step):
    """``(R (..., N, 2), a⁽ⁿ⁾, b⁽ⁿ⁾ (..., K, N, 2))`` of the measured cycle [d0]
    (unwrapped; :func:`jamshear.analysis.fourier.coefficients_from_sums`)."""
    del gamma0
    R, a, b = F.coefficients_from_sums(acc.sum_r, acc.sum_r_sin, acc.sum_r_cos, n_step)
    return R + acc.r_start, a, b


def _contacts_init(n, capacity, K, dtype):
    del n, K, dtype
    return jnp.zeros((capacity,), bool), jnp.zeros((capacity,), jnp.int32)


def _contacts_finalize(acc, gamma0, n_step):
    """Contact changes of each listed pair in the measured cycle, ``(..., P)`` (N_cc =
    Σ ⌊t_p/2⌋ is derived in the result assembly, shared with AQS)."""
    del gamma0, n_step
    return acc.toggles


def _pair_stress_init(n, capacity, K, dtype):
    del n, K
    return jnp.zeros((capacity,), dtype), jnp.zeros((capacity,), dtype)


def _pair_stress_finalize(acc, gamma0, n_step):
    """Per-pair moduli ``(G'_p, G''_p) = 2 Σ σ_p (sin θ, cos θ) / (n_step γ0)``,
    ``(..., P)`` [k] (they sum to G', G'')."""
    scale = n_step * jnp.asarray(gamma0)[..., None]
    return 2.0 * acc.pair_sin / scale, 2.0 * acc.pair_cos / scale


STRESS = Accumulator("stress", ("sum_sin", "sum_cos", "sum_diag"), _stress_init,
                     update_stress, _stress_finalize)
POSITIONS = Accumulator("positions", ("r_start", "sum_r", "sum_r_sin", "sum_r_cos"),
                        _positions_init, update_positions, _positions_finalize)
CONTACTS = Accumulator("contacts", ("prev_contact", "toggles"), _contacts_init,
                       update_contacts, _contacts_finalize)
PAIR_STRESS = Accumulator("pair_stress", ("pair_sin", "pair_cos"), _pair_stress_init,
                          update_pair_stress, _pair_stress_finalize)
ACCUMULATORS = (STRESS, POSITIONS, CONTACTS, PAIR_STRESS)  # in the field order
