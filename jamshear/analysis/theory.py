"""The paper's first-order theory of G' and G'' from closed trajectories (Eqs. 14, 15;
supplement "Details of the theoretical analysis", "Components of shear moduli"; docs/model.md §8).

With ``r̃_i(θ) = R_i + a_i⁽¹⁾ sin θ + b_i⁽¹⁾ cos θ + …`` (Eq. 8) and the pair separation
``r_ij(θ) = R_ij + γ0 Y_ij sin θ e_x + Σ_n (a_ij⁽ⁿ⁾ sin nθ + b_ij⁽ⁿ⁾ cos nθ)`` (Eq. 13),
expanding the stress (Eq. 6) to first order in γ0 (``|a|, |b| ~ γ0``) and projecting on
``sin θ`` and ``cos θ`` gives, with ``Ψ(r) = −U'(r)/r`` and each pair once (i < j):

    G'_T1  = −(1/L²) Σ X² Y² Ψ'(R) / R                       (affine)
    G'_T2  = −(1/L²) Σ Y² Ψ(R)                               (affine)
    G'_T3  = −(1/L²) Σ (a_x Y + X a_y) Ψ(R) / γ0             (non-affine)
    G'_T4  = −(1/L²) Σ X Y Ψ'(R) (R·a) / (γ0 R)              (non-affine)
    G''_T1 = −(1/L²) Σ (b_x Y + X b_y) Ψ(R) / γ0
    G''_T2 = −(1/L²) Σ X Y Ψ'(R) (R·b) / (γ0 R)

where ``(X, Y) = R_ij`` (minimum image at γ = 0), ``a = a_ij⁽¹⁾``, ``b = b_ij⁽¹⁾``. The paper's
``Σ_{i,j}`` is read as ``Σ_{i<j}``, consistent with the derivation from Eq. 6 (its
``Σ_{(i,j)}``) — with this reading ``G'_T1 + G'_T2`` is exactly the Born modulus
``(1/L²) ∂²U/∂γ²`` at the centres. For the harmonic contact ``U = k/2 (d − r)²``:
``Ψ = k (d − r)/r`` and ``Ψ' = −k d / r²`` for ``r < d``, both 0 otherwise.
The ensemble average ``⟨·⟩`` is left to the caller (per-sample values, batch axes ``...``).
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jamshear import energy, pairs as pairs_mod
from jamshear.analysis.fourier import reconstruct
from jamshear.analysis.moduli import harmonics, phase_grid
from jamshear.pairs import PairList

Array = jnp.ndarray

_TRACED_CAPACITY_PER_PARTICLE = 4  # pairs per particle reserved when sizes are traced


class TheoryModuli(NamedTuple):
    """First-order theory moduli per sample, each ``(...)`` [k]."""

    G_T1: Array  # affine, X²Y²Ψ' term
    G_T2: Array  # affine, Y²Ψ term
    G_T3: Array  # non-affine, a⁽¹⁾ Ψ term
    G_T4: Array  # non-affine, a⁽¹⁾ Ψ' term
    G_T: Array  # G'_T = Σ G'_Tn (Eq. 14)
    Gpp_T1: Array  # b⁽¹⁾ Ψ term
    Gpp_T2: Array  # b⁽¹⁾ Ψ' term
    Gpp_T: Array  # G''_T (Eq. 15)
    overflow: Array  # bool: the automatic pair list was too small (results invalid)


def centre_pairs(R, diameters, L, capacity: int | None = None) -> PairList:
    """Half pair list of the centres ``R (..., N, 2)`` at γ = 0 with ``r_list = max d``.

    Outside jit the capacity is sized from the candidate count (never overflows);
    under jit (traced inputs) ``r_list = 1 d0`` (the large diameter of the mixture, docs/model.md §1)
    and ``capacity = 4 N`` unless given — check the ``overflow`` flag.
    """
    R = jnp.asarray(R)
    n = R.shape[-2]
    L = jnp.asarray(L, R.dtype)
    s = R / L[..., None, None]
    traced = any(isinstance(x, jax.core.Tracer) for x in (R, diameters, L))
    if traced:
        r_list = 1.0
        cap = capacity or _TRACED_CAPACITY_PER_PARTICLE * n
        return pairs_mod.build_fn(s, diameters, L, 0.0, r_list, cap)
    r_list = float(np.max(np.asarray(diameters))) * (1.0 + 1e-12)
    if capacity is None:
        count = pairs_mod.count_candidates(s, L, jnp.zeros_like(L), r_list)
        capacity = pairs_mod.suggest_capacity(count, factor=1.0, quantum=64)
    return pairs_mod.build(s, diameters, L, jnp.zeros_like(L), r_list, capacity)


def pair_contributions(R, a1, b1, L, gamma0, pairs: PairList, k=1.0):
    """Per-pair terms of :class:`TheoryModuli`, ``(..., P, 6)`` in the order
    ``(G'_T1, G'_T2, G'_T3, G'_T4, G''_T1, G''_T2)``; sum over ``P`` gives the moduli.

    Use it to split the theory into pair classes (e.g. pairs in contact throughout the
    last cycle vs pairs whose contact opens or closes, see :mod:`.contacts`).
    """
    R = jnp.asarray(R)
    L = jnp.asarray(L, R.dtype)
    s = R / L[..., None, None]
    dr, r, du, _, contact = energy.pair_terms(s, pairs, L, jnp.zeros_like(L), k)
    kk = jnp.asarray(k)[..., None]
    psi = -du / r
    dpsi = jnp.where(contact, -kk / r, 0.0) + du / r**2  # Ψ' = −U''/r + U'/r²
    X, Y = dr[..., 0], dr[..., 1]
    aij = energy.gather(a1, pairs.i) - energy.gather(a1, pairs.j)
    bij = energy.gather(b1, pairs.i) - energy.gather(b1, pairs.j)
    g0 = jnp.asarray(gamma0)[..., None]
    c = -1.0 / (L**2)[..., None]
    t1 = c * X**2 * Y**2 * dpsi / r
    t2 = c * Y**2 * psi
    t3 = c * (aij[..., 0] * Y + X * aij[..., 1]) * psi / g0
    t4 = c * X * Y * dpsi * (X * aij[..., 0] + Y * aij[..., 1]) / (g0 * r)
    u1 = c * (bij[..., 0] * Y + X * bij[..., 1]) * psi / g0
    u2 = c * X * Y * dpsi * (X * bij[..., 0] + Y * bij[..., 1]) / (g0 * r)
    terms = jnp.stack([t1, t2, t3, t4, u1, u2], axis=-1)
    return jnp.where(contact[..., None], terms, 0.0)


def theory_moduli(R, a1, b1, diameters, L, gamma0, k=1.0, pairs: PairList | None = None,
                  pair_weights=None) -> TheoryModuli:
    """``G'_T`` (four components) and ``G''_T`` (two) of Eqs. 14, 15 for each sample.

    Args:
      R: non-affine trajectory centres ``(..., N, 2)`` [d0] (Eq. 9; unwrapped is fine).
      a1, b1: first-harmonic coefficients ``a_i⁽¹⁾, b_i⁽¹⁾`` ``(..., N, 2)`` [d0].
      diameters: ``(..., N)`` [d0]; L: box side ``(...)``; gamma0: amplitude ``(...)``.
      k: contact stiffness.
      pairs: half pair list at the centres (fractional ``R/L``, γ = 0); built with
        :func:`centre_pairs` if None.
      pair_weights: optional ``(..., P)`` weights of the pairs (e.g. a 0/1 mask of a pair
        class); the moduli are then the weighted sums.
    Returns:
      :class:`TheoryModuli`.
    """
    if pairs is None:
        pairs = centre_pairs(R, diameters, L)
    terms = pair_contributions(R, a1, b1, L, gamma0, pairs, k)
    if pair_weights is not None:
        terms = terms * jnp.asarray(pair_weights, terms.dtype)[..., None]
    t = jnp.sum(terms, axis=-2)
    g1, g2, g3, g4, h1, h2 = (t[..., q] for q in range(6))
    return TheoryModuli(g1, g2, g3, g4, g1 + g2 + g3 + g4, h1, h2, h1 + h2,
                        jnp.asarray(pairs.overflow))


def stress_along(traj, pairs: PairList, L, gamma):
    """Exact shear stress (Eq. 6) along a non-affine trajectory.

    ``traj (..., T, N, 2)`` non-affine positions ``L s``; ``gamma (T,)`` strains; the pair
    list (batch ``...``) must hold every pair that comes into contact. Returns ``(..., T)``.
    """
    L = jnp.asarray(L)
    s = jnp.moveaxis(jnp.asarray(traj), -3, 0) / L[..., None, None]

    def one(x):
        st, g = x
        return energy.shear_stress(st, pairs, L, jnp.broadcast_to(g, L.shape))

    return jnp.moveaxis(jax.lax.map(one, (s, jnp.asarray(gamma))), 0, -1)


def reconstructed_moduli(R, a, b, L, gamma0, pairs: PairList, n_modes, n_points: int = 256,
                         K: int = 3):
    """``(G'_n, G''_n)`` of the exact stress along the trajectory rebuilt from its first
    ``n_modes`` Fourier modes (beyond the paper): how much of G', G'' the truncated loop
    carries, with no linearisation. ``pairs`` must cover the reconstructed loop (build
    with a skin ≳ 2 max|a|+|b|). Returns ``(..., K)`` each. Jitted (``n_points`` and
    ``K`` static, ``n_modes`` traced): one compilation serves every ``n_modes`` and every
    call with the same shapes.
    """
    return _reconstructed_moduli(R, a, b, L, gamma0, pairs, n_modes, int(n_points), int(K))


@partial(jax.jit, static_argnums=(7, 8))
def _reconstructed_moduli(R, a, b, L, gamma0, pairs, n_modes, n_points, K):
    theta = phase_grid(n_points)
    traj = reconstruct(R, a, b, theta, n_modes)
    gamma = jnp.asarray(gamma0)[..., None] * jnp.sin(theta)
    gamma = jnp.moveaxis(jnp.broadcast_to(gamma, jnp.shape(L) + (n_points,)), -1, 0)
    L = jnp.asarray(L)
    s = jnp.moveaxis(traj, -3, 0) / L[..., None, None]
    sig = jax.lax.map(lambda x: energy.shear_stress(x[0], pairs, L, x[1]), (s, gamma))
    return harmonics(jnp.moveaxis(sig, 0, -1), gamma0, K)
