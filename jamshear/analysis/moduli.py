"""Storage and loss moduli and their higher harmonics (paper Eqs. 4, 5; docs/model.md §5).

Convention (paper Eq. 2 and supplement "Non-linear viscoelastic moduli"): the strain is
``γ(θ) = γ0 sin θ``, ``θ = ω t``, and the stress over one period is expanded as

    σ(θ) = γ0 Σ_{n≥1} (G'_n sin nθ + G''_n cos nθ),

so ``G'_n = (1/π γ0) ∫₀^{2π} σ sin nθ dθ``, ``G''_n = (1/π γ0) ∫₀^{2π} σ cos nθ dθ`` and
``G' = G'_1``, ``G'' = G''_1`` (Eqs. 4, 5). Integrals over a period are evaluated by the
rectangle rule on the uniform periodic grid ``θ_m = 2π m / M``, ``m = 0..M−1``, which is
exact for trigonometric polynomials of degree < M/2 (spectral accuracy for smooth σ).
Units: σ and the moduli in k/d0^0 (2D stress = force / length, k = 1).
"""

from __future__ import annotations

import jax.numpy as jnp

from jamshear.protocol import phase

Array = jnp.ndarray


def phase_grid(n_points: int) -> Array:
    """Uniform periodic grid ``θ_m = 2π m / n_points``, ``m = 0..n_points−1`` (the
    protocol's phase :func:`jamshear.protocol.phase` of a cycle of n_points steps)."""
    return phase(jnp.arange(n_points), n_points)


def harmonics_from_sums(sum_sin, sum_cos, gamma0, n_points):
    """Moduli ``(G'_n, G''_n)`` from accumulated rectangle-rule sums.

    Args:
      sum_sin: ``Σ_m σ(θ_m) sin nθ_m``, shape ``(..., K)`` for ``n = 1..K``.
      sum_cos: ``Σ_m σ(θ_m) cos nθ_m``, shape ``(..., K)``.
      gamma0: strain amplitude, broadcastable to ``(...)``.
      n_points: number of grid points ``M`` of the period (steps per cycle).
    Returns:
      ``(G'_n, G''_n)`` each ``(..., K)``: ``G'_n = 2 sum_sin / (M γ0)``, i.e.
      ``(1/π γ0) ∫ σ sin nθ dθ`` with ``dθ = 2π/M``.
    """
    scale = 2.0 / (n_points * jnp.asarray(gamma0)[..., None])
    return scale * jnp.asarray(sum_sin), scale * jnp.asarray(sum_cos)


def projection_sums(sigma, K: int):
    """``(Σ_m σ_m sin nθ_m, Σ_m σ_m cos nθ_m)`` for ``n = 1..K``; ``sigma (..., M)``."""
    sigma = jnp.asarray(sigma)
    m = sigma.shape[-1]
    nth = jnp.arange(1, K + 1)[:, None] * phase_grid(m)[None, :]  # (K, M)
    return sigma @ jnp.sin(nth).T, sigma @ jnp.cos(nth).T


def harmonics(sigma, gamma0, K: int):
    """``(G'_n, G''_n)``, ``(..., K)``, of ``sigma (..., M)`` sampled at ``θ_m = 2πm/M``."""
    sigma = jnp.asarray(sigma)
    ss, sc = projection_sums(sigma, K)
    return harmonics_from_sums(ss, sc, gamma0, sigma.shape[-1])


def stress_from_harmonics(G_storage_n, G_loss_n, gamma0, theta):
    """Inverse of :func:`harmonics`: ``σ(θ) = γ0 Σ_n (G'_n sin nθ + G''_n cos nθ)``.

    ``G_storage_n, G_loss_n (..., K)``, ``theta (T,)`` → ``(..., T)``.
    """
    K = jnp.shape(G_storage_n)[-1]
    nth = jnp.arange(1, K + 1)[:, None] * jnp.asarray(theta)[None, :]
    s = jnp.asarray(G_storage_n) @ jnp.sin(nth) + jnp.asarray(G_loss_n) @ jnp.cos(nth)
    return jnp.asarray(gamma0)[..., None] * s


def higher_harmonic_ratio(G_storage_n, G_loss_n):
    """``sqrt(Σ_{n≥2} (G'_n² + G''_n²)) / sqrt(G'_1² + G''_1²)``, shape ``(...)``.

    Zero for a linear response; the supplement finds it negligible in the absorbing state.
    """
    p = jnp.asarray(G_storage_n) ** 2 + jnp.asarray(G_loss_n) ** 2
    return jnp.sqrt(jnp.sum(p[..., 1:], axis=-1) / p[..., 0])


def ensemble_mean(x, axis: int = 0):
    """Ensemble mean and its standard error over ``axis`` (the samples).

    ``SE = std(x, ddof=1) / sqrt(S)`` for ``S`` samples; ``SE = 0`` when ``S = 1``.
    Returns ``(mean, se)`` with ``axis`` removed.
    """
    x = jnp.asarray(x)
    s = x.shape[axis]
    mean = jnp.mean(x, axis=axis)
    if s < 2:
        return mean, jnp.zeros_like(mean)
    se = jnp.std(x, axis=axis, ddof=1) / jnp.sqrt(s)
    return mean, se
