"""Large-amplitude oscillatory shear (LAOS) view of the harmonics (beyond the paper).

Ewoldt, Hosoi & McKinley, J. Rheol. 52, 1427 (2008), with the paper's convention
``γ = γ0 sin θ``, ``γ̇ = γ0 ω cos θ`` and ``σ = γ0 Σ_n (G'_n sin nθ + G''_n cos nθ)``
(identical to Ewoldt's). For odd n, with ``x = γ/γ0 = sin θ`` and ``y = γ̇/γ̇0 = cos θ``:

    σ'(x)  = γ0  Σ_{n odd} e_n T_n(x),   e_n = G'_n (−1)^((n−1)/2),
    σ''(y) = γ̇0 Σ_{n odd} v_n T_n(y),   v_n = G''_n / ω,

(``T_n`` Chebyshev polynomials of the first kind; from ``sin nθ = (−1)^((n−1)/2) T_n(sin θ)``
and ``cos nθ = T_n(cos θ)``), so that ``σ = σ'(x) + σ''(y)`` exactly when only odd harmonics
are present. σ' is the elastic stress (σ vs γ at fixed sign of γ̇ averaged out), σ'' the
viscous stress. Even harmonics (absent for a symmetric material response) have no such
decomposition and are not part of e_n, v_n. Derived measures (Ewoldt Eqs. 17–20):
``G'_M = Σ n e_n (−1)^((n−1)/2)`` (tangent at γ = 0), ``G'_L = Σ e_n`` (secant at γ = γ0),
``η'_M = Σ n v_n (−1)^((n−1)/2)``, ``η'_L = Σ v_n``; ``S = (G'_L − G'_M)/G'_L``,
``T = (η'_L − η'_M)/η'_L``. Units: e_n in k, v_n in k τ0.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from jamshear.analysis.moduli import phase_grid, stress_from_harmonics

Array = jnp.ndarray


class Chebyshev(NamedTuple):
    """Chebyshev coefficients of the odd harmonics ``n = 1, 3, 5, … ≤ K``."""

    n: Array  # (J,) the odd orders
    e: Array  # (..., J) elastic e_n [k]
    v: Array  # (..., J) viscous v_n [k τ0]


class LaosMeasures(NamedTuple):
    G_M: Array  # minimum-strain (tangent) modulus
    G_L: Array  # large-strain (secant) modulus
    eta_M: Array  # minimum-rate dynamic viscosity
    eta_L: Array  # large-rate dynamic viscosity
    S: Array  # stiffening ratio (G_L − G_M)/G_L
    T: Array  # thickening ratio (η_L − η_M)/η_L


class Lissajous(NamedTuple):
    theta: Array  # (T,)
    gamma: Array  # (..., T) strain γ0 sin θ
    gamma_dot: Array  # (..., T) strain rate γ0 ω cos θ
    sigma: Array  # (..., T) full stress from all harmonics
    sigma_elastic: Array  # (..., T) σ'(x = sin θ)
    sigma_viscous: Array  # (..., T) σ''(y = cos θ)


def chebyshev(G_storage_n, G_loss_n, omega) -> Chebyshev:
    """``e_n, v_n`` (odd n) from ``G'_n, G''_n (..., K)`` (K axis: n = 1..K), ω ``(...)``.

    ``v_n`` is a viscosity (G''_n/ω) and is undefined in the quasi-static limit: it is
    NaN where ω ≤ 0 (AQS run files have ω = 0)."""
    gs = jnp.asarray(G_storage_n)
    K = gs.shape[-1]
    n = jnp.arange(1, K + 1, 2)
    sign = jnp.where(((n - 1) // 2) % 2 == 0, 1.0, -1.0)
    e = gs[..., n - 1] * sign
    w = jnp.asarray(omega, jnp.result_type(float))[..., None]
    v = jnp.where(w > 0, jnp.asarray(G_loss_n)[..., n - 1] / jnp.where(w > 0, w, 1.0), jnp.nan)
    return Chebyshev(n, e, v)


def chebyshev_t(n, x):
    """``T_n(x)`` for integer orders ``n (J,)`` and ``x (..., T)`` → ``(..., J, T)``;
    ``T_n(x) = cos(n arccos x)`` on [−1, 1]."""
    x = jnp.clip(jnp.asarray(x), -1.0, 1.0)
    return jnp.cos(jnp.asarray(n)[:, None] * jnp.arccos(x)[..., None, :])


def measures(c: Chebyshev) -> LaosMeasures:
    """Ewoldt's G'_M, G'_L, η'_M, η'_L and the ratios S, T."""
    sign = jnp.where(((c.n - 1) // 2) % 2 == 0, 1.0, -1.0)
    gm = jnp.sum(c.n * sign * c.e, axis=-1)
    gl = jnp.sum(c.e, axis=-1)
    em = jnp.sum(c.n * sign * c.v, axis=-1)
    el = jnp.sum(c.v, axis=-1)
    return LaosMeasures(gm, gl, em, el, (gl - gm) / gl, (el - em) / el)


def lissajous(G_storage_n, G_loss_n, gamma0, omega, n_points: int = 200) -> Lissajous:
    """Elastic (σ vs γ) and viscous (σ vs γ̇) Lissajous curves over one period.

    ``theta`` is the uniform grid ``2π m/n_points``; plot ``sigma`` against ``gamma``
    (elastic view, with ``sigma_elastic`` its odd-in-γ backbone) and against ``gamma_dot``
    (viscous view, with ``sigma_viscous``).
    """
    theta = phase_grid(n_points)
    g0 = jnp.asarray(gamma0)[..., None]
    w = jnp.asarray(omega)[..., None]
    c = chebyshev(G_storage_n, G_loss_n, omega)
    x = jnp.broadcast_to(jnp.sin(theta), g0.shape[:-1] + (n_points,))
    y = jnp.broadcast_to(jnp.cos(theta), g0.shape[:-1] + (n_points,))
    sig_e = g0 * jnp.einsum("...j,...jt->...t", c.e, chebyshev_t(c.n, x))
    sig_v = g0 * w * jnp.einsum("...j,...jt->...t", c.v, chebyshev_t(c.n, y))
    sigma = stress_from_harmonics(G_storage_n, G_loss_n, gamma0, theta)
    return Lissajous(theta, g0 * x, g0 * w * y, sigma, sig_e, sig_v)
