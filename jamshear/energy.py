"""Harmonic contacts over a half pair list: energy, forces, stress, Born term (docs/model.md §1, §5).

Pair energy ``U(r) = k/2 (d_ij − r)² Θ(d_ij − r)``, ``d_ij = (d_i + d_j)/2``, each pair
once. All functions take fractional positions ``s`` of shape ``(..., N, 2)`` together with
a :class:`~jamshear.pairs.PairList` and per-sample ``L``, ``γ`` of shape ``(...)``, and are
pure JAX (jit / vmap / grad). A batch is treated as one system with offset indices
(gathers with batch dimensions, one flattened scatter-add), which measures faster than
``vmap`` of a scatter.

Signs. ``σ = (1/L²) Σ_{i<j} x_ij y_ij U'(r_ij)/r_ij`` (paper Eq. 6) equals
``(1/L²) ∂U/∂γ`` at fixed ``s`` and grows with γ. The pressure is the virial
``P = −(1/2L²) Σ_{i<j} r_ij U'(r_ij)`` (positive when compressed).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from jamshear import batching
from jamshear.pairs import PairList
from jamshear.space import minimum_image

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
    (differentiable; the steppers use the equal but faster
    :func:`jamshear.dynamics.kernels.pair_pass_complex`, checked against this one in
    tests/test_kernels.py).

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
