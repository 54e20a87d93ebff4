"""Absorbing and plastic states, the period of closed trajectories and γ_c (docs/model.md §7).

Supplement "Particle displacement and yielding strain amplitude":

    dr_m(n) = Σ_i |r_i(nT) − r_i((n−m)T)| / N,     dr(n) = min_{1≤m≤M_max} dr_m(n),

from stroboscopic positions at cycle ends (γ = 0 there, so the non-affine and lab
positions coincide; use *unwrapped* positions ``L s``). A sample is absorbing when
``dr(n_c) < d_c = 1e-4 d0``, else plastic; the period ``M`` of a closed trajectory
(supplement "Effect of trajectories with longer periods") is the smallest ``m`` whose
``dr_m`` is below ``d_c`` — not the raw argmin, since a period-1 trajectory has every
``dr_m`` at round-off and their order is noise. For a plastic sample ``M`` is the argmin.
"""

from __future__ import annotations

import jax.numpy as jnp

Array = jnp.ndarray

D_C = 1e-4  # absorbing threshold d_c in d0 (paper)


def displacements(strobe, m_max: int = 4):
    """``dr_m(n)`` for cycles ``n = 1..C`` and ``m = 1..m_max``.

    Args:
      strobe: unwrapped positions at the cycle ends ``n = 0..C``, ``(..., C+1, N, 2)`` [d0].
      m_max: largest lag (static).
    Returns:
      ``(..., C, m_max)``; ``+inf`` where ``n − m < 0`` (no earlier cycle to compare).
    """
    strobe = jnp.asarray(strobe)
    c = strobe.shape[-3] - 1
    cols = []
    for m in range(1, m_max + 1):
        if m > c:
            cols.append(jnp.full(strobe.shape[:-3] + (c,), jnp.inf, strobe.dtype))
            continue
        d = jnp.linalg.norm(strobe[..., m:, :, :] - strobe[..., :-m, :, :], axis=-1)
        d = jnp.mean(d, axis=-1)  # (..., C+1−m) for n = m..C
        pad = jnp.full(strobe.shape[:-3] + (m - 1,), jnp.inf, strobe.dtype)
        cols.append(jnp.concatenate([pad, d], axis=-1))
    return jnp.stack(cols, axis=-1)


def dr_series(dr_m):
    """``dr(n) = min_m dr_m(n)``: ``(..., C, m_max)`` → ``(..., C)``."""
    return jnp.min(jnp.asarray(dr_m), axis=-1)


def state(dr_m, d_c: float = D_C):
    """State at the last cycle: ``(dr, period, absorbing)``, each ``(...)``.

    ``dr = min_m dr_m(C)``; ``absorbing = dr < d_c``; ``period`` (int32, 1-based) is the
    smallest ``m`` with ``dr_m(C) < d_c`` if absorbing, else the minimising ``m``.
    """
    last = jnp.asarray(dr_m)[..., -1, :]
    dr = jnp.min(last, axis=-1)
    absorbing = dr < d_c
    below = last < d_c
    first_below = jnp.argmax(below, axis=-1)
    period = jnp.where(absorbing, first_below, jnp.argmin(last, axis=-1)) + 1
    return dr, period.astype(jnp.int32), absorbing


def yield_bracket(gamma0, fraction_absorbing, threshold: float = 0.5):
    """Bracket ``(lo, hi)`` of the yield amplitude γ_c from a γ0 sweep at fixed φ.

    After sorting by γ0, ``lo`` is the last γ0 with absorbing fraction ``≥ threshold``
    before the first drop below it and ``hi`` the γ0 of that drop (the paper's
    "0.04 < γ_c < 0.08"). One-sided when the sweep does not contain the crossing:
    ``(nan, γ0_min)`` (γ_c below the sweep: already its smallest amplitude is mostly
    plastic) and ``(γ0_max, nan)`` (γ_c above it: never mostly plastic).

    Args:
      gamma0: ``(G,)``; fraction_absorbing: ``(G,)`` in [0, 1].
    """
    g = jnp.asarray(gamma0, dtype=float)
    f = jnp.asarray(fraction_absorbing, dtype=float)
    order = jnp.argsort(g)
    g, f = g[order], f[order]
    above = f >= threshold
    cross = above[:-1] & ~above[1:]
    found = jnp.any(cross)
    i = jnp.argmax(cross)
    nan = jnp.asarray(jnp.nan, g.dtype)
    below_sweep = ~above[0]
    above_sweep = ~found & above[-1]
    lo = jnp.where(found & ~below_sweep, g[i], jnp.where(above_sweep, g[-1], nan))
    hi = jnp.where(below_sweep, g[0], jnp.where(found, g[i + 1], nan))
    return lo, hi
