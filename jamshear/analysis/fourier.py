"""Fourier analysis of non-affine trajectories (paper Eqs. 8–11, 16; docs/model.md §6).

For the non-affine position ``r̃_i(θ) = r_i − γ y_i e_x = L s_i`` (unwrapped over the last
cycle) the paper writes

    r̃_i(θ) = R_i + Σ_{n≥1} (a_i⁽ⁿ⁾ sin nθ + b_i⁽ⁿ⁾ cos nθ),                  (Eq. 8)
    R_i = (1/2π) ∫ r̃_i dθ,  a_i⁽ⁿ⁾ = (1/π) ∫ sin nθ r̃_i dθ,  b_i⁽ⁿ⁾ = (1/π) ∫ cos nθ r̃_i dθ.

Integrals use the rectangle rule on the periodic grid ``θ_m = 2π m/M`` (exact for
trajectories that are trigonometric polynomials of degree < M/2). Shapes: positions
``(..., N, 2)``, coefficients ``a, b (..., K, N, 2)`` with axis ``K`` for ``n = 1..K``.
Lengths in d0.
"""

from __future__ import annotations

import jax.numpy as jnp

from jamshear.analysis.moduli import phase_grid

Array = jnp.ndarray


def coefficients_from_sums(sum_r, sum_r_sin, sum_r_cos, n_points):
    """``(R, a, b)`` from rectangle-rule sums accumulated over ``n_points`` phases.

    Args:
      sum_r: ``Σ_m r̃(θ_m)``, ``(..., N, 2)``.
      sum_r_sin, sum_r_cos: ``Σ_m r̃(θ_m) sin nθ_m`` (``cos``), ``(..., K, N, 2)``.
      n_points: ``M``.
    Returns:
      ``R = sum_r / M``, ``a = 2 sum_r_sin / M``, ``b = 2 sum_r_cos / M``.
    """
    return (jnp.asarray(sum_r) / n_points, 2.0 * jnp.asarray(sum_r_sin) / n_points,
            2.0 * jnp.asarray(sum_r_cos) / n_points)


def coefficients(traj, K: int):
    """``(R, a, b)`` of ``traj (..., M, N, 2)`` sampled at ``θ_m = 2πm/M`` (Eqs. 9–11)."""
    traj = jnp.asarray(traj)
    m = traj.shape[-3]
    nth = jnp.arange(1, K + 1)[:, None] * phase_grid(m)[None, :]  # (K, M)
    ssin = jnp.einsum("km,...mnd->...knd", jnp.sin(nth), traj)
    scos = jnp.einsum("km,...mnd->...knd", jnp.cos(nth), traj)
    return coefficients_from_sums(jnp.sum(traj, axis=-3), ssin, scos, m)


def magnitudes(a):
    """``a⁽ⁿ⁾ = Σ_i ⟨|a_i⁽ⁿ⁾|⟩ / N`` (paper, Fig. 4): mean of ``|a_i⁽ⁿ⁾|`` over particles and
    over any leading (sample) axes. ``a (..., K, N, 2)`` → ``(K,)``."""
    norm = jnp.linalg.norm(jnp.asarray(a), axis=-1)  # (..., K, N)
    norm = jnp.moveaxis(norm, -2, 0).reshape(norm.shape[-2], -1)
    return jnp.mean(norm, axis=-1)


def reconstruct(R, a, b, theta, n_modes):
    """Truncated series ``R + Σ_{n ≤ n_modes} (a⁽ⁿ⁾ sin nθ + b⁽ⁿ⁾ cos nθ)`` (Eq. 8; supplement
    Fig. S15). ``n_modes`` may be traced (modes beyond it are weighted by 0).

    Args:
      R: ``(..., N, 2)``; a, b: ``(..., K, N, 2)``; theta: ``(T,)``.
    Returns:
      ``(..., T, N, 2)``.
    """
    a = jnp.asarray(a)
    K = a.shape[-3]
    n = jnp.arange(1, K + 1)
    w = (n <= n_modes).astype(a.dtype)
    nth = n[:, None] * jnp.asarray(theta)[None, :]  # (K, T)
    sin = jnp.sin(nth) * w[:, None]
    cos = jnp.cos(nth) * w[:, None]
    osc = jnp.einsum("kt,...knd->...tnd", sin, a) + jnp.einsum(
        "kt,...knd->...tnd", cos, jnp.asarray(b))
    return jnp.asarray(R)[..., None, :, :] + osc
