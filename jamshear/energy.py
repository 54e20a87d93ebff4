"""Harmonic contacts over a half pair list: energy, forces, stress, Born term (docs/model.md §1, §5).

Pair energy ``U(r) = k/2 (d_ij − r)² Θ(d_ij − r)``, ``d_ij = (d_i + d_j)/2``, each pair
once. All functions take fractional positions ``s`` of shape ``(..., N, 2)`` together with
a :class:`~jamshear.pairs.PairList` and per-sample ``L``, ``γ`` of shape ``(...)``, and are
pure JAX (jit / vmap / grad). In the plain functions a batch is treated as one system
with offset indices (gathers with batch dimensions, one flattened scatter-add), which
measures faster than ``vmap`` of a scatter; :func:`pair_pass_complex` maps over the
batch on CPU instead (its section below).

Two pair passes: :func:`pair_pass`, the plain, differentiable one (the tests'
reference), and :func:`pair_pass_complex`, the same formulas as the steppers' tuned
kernel (forces as ``F_x + i F_y``; the last section of this module says what makes it
faster); tests/test_kernels.py holds them equal to round-off.

Signs. ``σ = (1/L²) Σ_{i<j} x_ij y_ij U'(r_ij)/r_ij`` (paper Eq. 6) equals
``(1/L²) ∂U/∂γ`` at fixed ``s`` and grows with γ. The pressure is the virial
``P = −(1/2L²) Σ_{i<j} r_ij U'(r_ij)`` (positive when compressed).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from jax import lax

from jamshear import batching
from jamshear.pairs import PairList
from jamshear.space import minimum_image, minimum_image_xy

Array = jnp.ndarray


def gather(x, idx):
    """``x[..., idx, :]`` with matching batch axes: ``x (..., N, D)``, ``idx (..., P)``."""
    return jnp.take_along_axis(x, idx[..., None], axis=-2)


def scatter_add(values, idx, n: int):
    """Sum ``values (..., P, D)`` into ``(..., N, D)`` rows ``idx (..., P)``.

    The batch is flattened with offsets ``b N`` so XLA sees one scatter.
    """
    batch = idx.shape[:-1]
    d = values.shape[-1]
    if not batch:
        return jnp.zeros((n, d), values.dtype).at[idx].add(values)
    nb = math.prod(batch)
    flat = batching.offset_indices(idx.reshape(nb, -1), n)
    out = jnp.zeros((nb * n, d), values.dtype).at[flat].add(values.reshape(-1, d))
    return out.reshape(batch + (n, d))


def _b(x):
    """Per-sample scalar ``(...)`` → broadcastable against per-pair ``(..., P)``."""
    return jnp.asarray(x)[..., None]


def separations(s, pairs: PairList, L, gamma):
    """Lees–Edwards pair separations ``r_i − r_j`` in the lab frame, ``(..., P, 2)``."""
    ds = gather(s, pairs.i) - gather(s, pairs.j)
    return minimum_image(ds, _b(L), _b(gamma))


def _safe_norm(dr, mask):
    r2 = jnp.sum(dr * dr, axis=-1)
    r2 = jnp.where(mask, r2, 1.0)
    return jnp.sqrt(r2)


def pair_terms(s, pairs: PairList, L, gamma, k=1.0):
    """Per-pair ``(dr, r, U'(r), overlap δ = d_ij − r, in_contact)``; padding has U' = 0."""
    dr = separations(s, pairs, L, gamma)
    r = _safe_norm(dr, pairs.mask)
    overlap = pairs.dij - r
    contact = pairs.mask & (overlap > 0)
    du = jnp.where(contact, -_b(k) * overlap, 0.0)
    return dr, r, du, overlap, contact


def energy(s, pairs: PairList, L, gamma, k=1.0) -> Array:
    """Total energy ``U = Σ_{i<j} k/2 (d_ij − r_ij)² Θ(d_ij − r_ij)``, shape ``(...)``.

    Differentiable in ``s`` (giving the true ``∂U/∂s = Bᵀ ∂U/∂r``), ``L``, ``γ``, ``k``
    and the contact distances.
    """
    _, _, _, overlap, contact = pair_terms(s, pairs, L, gamma, k)
    return jnp.sum(jnp.where(contact, 0.5 * _b(k) * overlap**2, 0.0), axis=-1)


def forces(s, pairs: PairList, L, gamma, k=1.0) -> Array:
    """Lab-frame forces ``F_i = −∂U/∂r_i = Σ_j k (d_ij − r_ij) r̂_ij`` , ``(..., N, 2)``."""
    dr, r, du, _, _ = pair_terms(s, pairs, L, gamma, k)
    fij = (-du / r)[..., None] * dr  # force on i from j
    n = s.shape[-2]
    return scatter_add(fij, pairs.i, n) - scatter_add(fij, pairs.j, n)


def pair_pass(s, pairs: PairList, L, gamma, k=1.0):
    """Forces, stress and contacts in one pass over the pairs: the plain reference path
    (differentiable; the steppers use the equal but faster :func:`pair_pass_complex`,
    checked against this one in tests/test_kernels.py).

    ``F_i = Σ_j k (d_ij − r_ij) r̂_ij`` as :func:`forces`, ``σ = (1/L²) Σ_{i<j} x_ij y_ij
    U'(r_ij)/r_ij`` as :func:`shear_stress` (Eq. 6). Returns ``(F (..., N, 2)`` lab-frame
    forces [k d0], ``σ (...)`` [k], ``contact (..., P)`` bool``)``.
    """
    dr, r, du, _, contact = pair_terms(s, pairs, L, gamma, k)
    coef = -du / r
    fij = coef[..., None] * dr  # force on i from j
    n = s.shape[-2]
    force = scatter_add(fij, pairs.i, n) - scatter_add(fij, pairs.j, n)
    sigma = -jnp.sum(dr[..., 0] * dr[..., 1] * coef, axis=-1) / jnp.asarray(L) ** 2
    return force, sigma, contact


def fractional_velocity(force, L, gamma, zeta=1.0):
    """``ds/dt = B(γ)⁻¹ F / ζ`` with ``B⁻¹ = (1/L)[[1, −γ], [0, 1]]``, ``(..., N, 2)``."""
    inv = 1.0 / (jnp.asarray(zeta) * jnp.asarray(L))[..., None]
    g = jnp.asarray(gamma)[..., None]
    vx = inv * (force[..., 0] - g * force[..., 1])
    vy = inv * force[..., 1]
    return jnp.stack([vx, vy], axis=-1)


def shear_stress(s, pairs: PairList, L, gamma, k=1.0) -> Array:
    """Shear stress ``σ = (1/L²) Σ_{i<j} x_ij y_ij U'(r_ij)/r_ij`` (Eq. 6), ``(...)``."""
    dr, r, du, _, _ = pair_terms(s, pairs, L, gamma, k)
    return jnp.sum(dr[..., 0] * dr[..., 1] * du / r, axis=-1) / jnp.asarray(L) ** 2


def pressure(s, pairs: PairList, L, gamma, k=1.0) -> Array:
    """Virial pressure ``P = −(1/2L²) Σ_{i<j} r_ij U'(r_ij)`` (2D), ``(...)``."""
    _, r, du, _, _ = pair_terms(s, pairs, L, gamma, k)
    return -0.5 * jnp.sum(r * du, axis=-1) / jnp.asarray(L) ** 2


def born_modulus(s, pairs: PairList, L, gamma, k=1.0) -> Array:
    """Affine (Born) modulus ``(1/L²) ∂²U/∂γ²`` at fixed ``s``, ``(...)``.

    ``= (1/L²) Σ_{i<j} [U'' x²y²/r² + U' (y²/r − x²y²/r³)]`` with ``U'' = k`` in contact;
    equal to ``G'_T1 + G'_T2`` of the paper's supplement evaluated at these positions.
    """
    dr, r, du, _, contact = pair_terms(s, pairs, L, gamma, k)
    x, y = dr[..., 0], dr[..., 1]
    d2u = jnp.where(contact, _b(k), 0.0)
    term = d2u * (x * y / r) ** 2 + du * (y**2 / r - (x * y) ** 2 / r**3)
    return jnp.sum(term, axis=-1) / jnp.asarray(L) ** 2


def contact_mask(s, pairs: PairList, L, gamma) -> Array:
    """Pairs that overlap, ``(..., P)`` bool."""
    return pair_terms(s, pairs, L, gamma)[4]


def contacts_per_particle(contact, pairs: PairList, n: int) -> Array:
    """Number of contacts of each particle, ``(..., N)`` int32."""
    c = contact.astype(jnp.int32)[..., None]
    return (scatter_add(c, pairs.i, n) + scatter_add(c, pairs.j, n))[..., 0]


def rattlers(contact, pairs: PairList, n: int, min_contacts: int = 3) -> Array:
    """Rattlers: particles left with fewer than ``min_contacts`` (d + 1 in 2D) contacts
    after iteratively removing rattlers and their contacts, ``(..., N)`` bool."""

    def body(state):
        ratt, _ = state
        alive = contact & ~gather(ratt[..., None], pairs.i)[..., 0] & ~gather(
            ratt[..., None], pairs.j
        )[..., 0]
        z = contacts_per_particle(alive, pairs, n)
        new = ratt | (z < min_contacts)
        return new, jnp.any(new != ratt)

    ratt0 = jnp.zeros(contact.shape[:-1] + (n,), bool)
    ratt, _ = jax.lax.while_loop(lambda st: st[1], body, (ratt0, jnp.array(True)))
    return ratt


def contact_number(contact, pairs: PairList, n: int):
    """``(z, n_rattlers, n_contacts)`` with ``z = 2 N_c / (N − N_r)`` over non-rattlers,
    ``N_c`` counting contacts between non-rattlers. Shapes ``(...)``."""
    ratt = rattlers(contact, pairs, n)
    alive = contact & ~gather(ratt[..., None], pairs.i)[..., 0] & ~gather(
        ratt[..., None], pairs.j
    )[..., 0]
    n_c = jnp.sum(alive, axis=-1)
    n_r = jnp.sum(ratt, axis=-1)
    z = 2.0 * n_c / jnp.maximum(n - n_r, 1)
    return z, n_r, n_c

# ---------------------------------------------------------------- the fast pair pass
#
# The steppers' pair pass (drop-in for :func:`pair_pass`, the plain reference path;
# measured in ``benchmarks/bench_step.py``).
#
# Same physics, same outputs: for every listed pair ``i < j`` the Lees–Edwards separation
# (:func:`jamshear.space.minimum_image`: ``Δs_y ← Δs_y − round Δs_y``,
# ``u = Δs_x + γ Δs_y``, ``u ← u − round u``, ``r_ij = L (u, Δs_y)``), the harmonic force
# ``f_ij = k (d_ij − r) r_ij / r`` on ``i`` (``−f_ij`` on ``j``) for ``r < d_ij``, and the
# stress ``σ = (1/L²) Σ_{i<j} x_ij y_ij U'(r)/r = −(1/L²) Σ f_x y`` (paper Eq. 6).
#
# What makes it faster on CPU (XLA), measured at N = 1000 (see benchmarks/README.md):
#
# * per-component gathers from flat ``(N,)`` arrays of ``s_x``, ``s_y`` instead of
#   ``take_along_axis`` on ``(N, 2)`` (a generic gather with batch dimensions);
# * the pair force travels as one complex number ``f_x + i f_y``: one scatter per side
#   instead of two, and the ``j`` side is subtracted in place from the ``i`` side's result
#   (``scatter_sub`` on the output of the first scatter: no second zero buffer, no extra
#   pass to subtract two ``(N,)`` arrays);
# * the square root and the division share one loop: ``c = k (d_ij − r)/r`` is formed
#   *before* the contact test, which then reads ``c > 0`` (the sign of ``c`` is the sign of
#   ``δ = d_ij − r`` for ``k > 0``, ``r > 0``), so ``r`` has a single consumer. With the
#   test on ``δ`` (the plain path's form) XLA:CPU (jax 0.10) gives the division a fusion of
#   its own, and emits that small fusion through a path that round-trips every vector
#   through the stack (~7 µs for 3456 divisions, against ~2 µs for a division fused into
#   the square root's loop); this change alone took the pair pass from 32.8 to 25.6 µs
#   (N = 1000, 3456 slots, same process, interleaved);
# * gathers and scatters promise in-bounds indices (all list slots, padding included,
#   point at particles ``0..N−1``) and the ``i`` side declares its indices sorted;
# * on CPU a batch is processed one sample at a time (``lax.map``): each sample's pair
#   data stay in cache, which measures faster than one flattened system (N = 1000, B = 8:
#   24.2 against 28.8 µs per sample for the pair pass); on other backends the batch is one
#   flattened system (:func:`pair_pass_complex`, ``batch_mode``).
#
# The contact test and the force are evaluated as in the plain path (``r = sqrt(r²)``,
# ``c = k δ / r`` with ``δ = d_ij − r``, in contact iff ``δ > 0``, i.e. iff ``c > 0`` as long
# as ``k δ`` does not underflow, ``k δ > 1e-308``); only the summation order of the
# per-particle forces differs (round-off, ≤ 1e-13 relative, tested in
# ``tests/test_kernels.py``).

_IN_BOUNDS = lax.GatherScatterMode.PROMISE_IN_BOUNDS
_GATHER = lax.GatherDimensionNumbers(offset_dims=(), collapsed_slice_dims=(0,),
                                     start_index_map=(0,))
_SCATTER = lax.ScatterDimensionNumbers(update_window_dims=(), inserted_window_dims=(0,),
                                       scatter_dims_to_operand_dims=(0,))


def _take(x, idx, sorted_: bool = False):
    """``x[idx]`` for 1-D ``x`` and in-range ``idx (P,)``."""
    return lax.gather(x, idx[:, None], _GATHER, (1,), indices_are_sorted=sorted_,
                      mode=_IN_BOUNDS)


def _add_at(n: int, idx, values, sorted_: bool = False):
    """``zeros(n).at[idx].add(values)`` for in-range ``idx (P,)``."""
    out = jnp.zeros((n,), values.dtype)
    return lax.scatter_add(out, idx[:, None], values, _SCATTER, indices_are_sorted=sorted_,
                           mode=_IN_BOUNDS)


def _pair_core(s, i, j, mask, dij, L, gamma, k):
    """Forces ``(N,)`` complex, ``f_x y (P,)``, contacts ``(P,)`` and overlaps
    ``δ = d_ij − r (P,)`` of one system ``s (N, 2)``; ``L, γ, k`` scalars or per-pair
    ``(P,)``."""
    n = s.shape[0]
    # both coordinates in one gather per side (s_x + i s_y): the same bits as gathering
    # each (complex subtraction is per component), 6 % less time for the pass at N = 1000
    z = lax.complex(s[:, 0], s[:, 1])
    dz = _take(z, i, True) - _take(z, j)
    dx, dy = minimum_image_xy(dz.real, dz.imag, L, gamma)
    r = jnp.sqrt(jnp.where(mask, dx * dx + dy * dy, 1.0))
    delta = dij - r
    c = k * delta / r  # −U'(r)/r where δ = d_ij − r > 0; its sign is the sign of δ
    contact = mask & (c > 0)
    coef = jnp.where(contact, c, 0.0)
    f = lax.complex(coef * dx, coef * dy)
    force = lax.scatter_sub(_add_at(n, i, f, True), j[:, None], f, _SCATTER,
                            mode=_IN_BOUNDS)
    return force, f.real * dy, contact, delta


def _pair_pass_one(s, i, j, mask, dij, L, gamma, k):
    """One sample: ``s (N, 2)``, pair arrays ``(P,)``, scalars ``L, γ, k``; the four
    outputs of :func:`pair_pass_complex` and the overlaps ``δ (P,)``."""
    force, fx_y, contact, delta = _pair_core(s, i, j, mask, dij, L, gamma, k)
    return force, -jnp.sum(fx_y) / L**2, contact, -fx_y / L**2, delta


def pair_pass_overlaps(s, pairs: PairList, L, gamma, k):
    """:func:`pair_pass_complex` of one sample (``s (N, 2)``, pairs ``(P,)``, scalars
    ``L, γ, k``) with a fifth output, the overlaps ``δ = d_ij − r (P,)`` [d0] (> 0 in
    contact; meaningless where ``pairs.mask`` is false), for the adaptive stepper's
    prediction of contact changes (:mod:`jamshear.dynamics.rkc`)."""
    return _pair_pass_one(s, pairs.i, pairs.j, pairs.mask, pairs.dij, L, gamma, k)


def _pair_pass_flat(s, i, j, mask, dij, L, gamma, k):
    """A batch ``s (B, N, 2)``, pairs ``(B, P)``, ``L, γ, k (B,)`` as one system of B·N
    particles (indices offset by ``b N``; each sample's pairs keep their own box)."""
    nb, n = s.shape[:2]
    p = i.shape[-1]
    per_pair = [jnp.broadcast_to(x[:, None], (nb, p)).reshape(-1) for x in (L, gamma, k)]
    force, fx_y, contact, _ = _pair_core(s.reshape(nb * n, 2),
                                         batching.offset_indices(i, n),
                                         batching.offset_indices(j, n), mask.reshape(-1),
                                         dij.reshape(-1), *per_pair)
    fx_y = fx_y.reshape(nb, p)
    L2 = (L**2)[:, None]
    return (force.reshape(nb, n), -jnp.sum(fx_y, axis=-1) / L2[:, 0], contact.reshape(nb, p),
            -fx_y / L2)


def pair_pass_complex(s, pairs: PairList, L, gamma, k, batch_mode: str | None = None):
    """The engine's pair pass: :func:`pair_pass` with the forces as complex numbers ``F_x + i F_y``, shape
    ``(..., N)`` (what the stepper consumes: no ``(..., N, 2)`` copy in between), and a
    fourth output, the per-pair stress ``σ_p = x y U'(r)/(r L²) = −f_x y/L²``
    ``(..., P)`` (Eq. 6 before the pair sum; XLA drops it where it is not used).

    ``batch_mode`` (several samples: leading axes here, or the engine's ``vmap`` of a
    one-sample stepper, both through the rule of :func:`jamshear.batching.per_sample`):
    ``"map"`` runs the samples one after the other (``lax.map``; measured faster on CPU:
    each sample's data stay in cache), ``"flat"`` treats the batch as one system with
    offset indices (one set of large kernels: what an accelerator wants — chosen there by
    default, but not measured, as no GPU was lent to this project yet; same numbers as
    ``"map"`` to round-off, tested). Default: :func:`jamshear.batching.default_mode`
    (``"map"`` on the CPU backend, ``"flat"`` on any other).
    """
    fn = _PAIR_PASS[batching.check_mode(batch_mode)]
    s = jnp.asarray(s)
    batch = s.shape[:-2]
    scalars = [jnp.broadcast_to(jnp.asarray(x, s.dtype), batch) for x in (L, gamma, k)]
    # one sample: fn itself (under the engine's vmap, the rule of batching.per_sample)
    return batching.vmap_over_batch(
        lambda a: fn(*a), (s, pairs.i, pairs.j, pairs.mask, pairs.dij, *scalars), batch)


def _pair_pass_four(s, i, j, mask, dij, L, gamma, k):
    return _pair_pass_one(s, i, j, mask, dij, L, gamma, k)[:4]


# the pair pass of one sample with its batch rule, one per batch mode
_PAIR_PASS = {m: batching.per_sample(_pair_pass_four, _pair_pass_flat, mode=m)
              for m in batching.MODES}


def pair_pass_fast(s, pairs: PairList, L, gamma, k):
    """Forces, stress and contacts in one pass over the half pair list (the fast path,
    equal to :func:`pair_pass` to round-off).

    Args:
      s: fractional positions ``(..., N, 2)`` (unwrapped).
      pairs: :class:`~jamshear.pairs.PairList` with pair arrays ``(..., P)``.
      L, gamma, k: box side [d0], strain, spring constant [k]; shape ``(...)`` or
        scalars.
    Returns:
      ``(F (..., N, 2)`` lab-frame forces [k d0], ``σ (...)`` shear stress [k],
      ``contact (..., P)`` bool``)`` — as :func:`pair_pass`.
    """
    force, sigma, contact, _ = pair_pass_complex(s, pairs, L, gamma, k)
    return jnp.stack([force.real, force.imag], axis=-1), sigma, contact
