"""The sheared periodic box and its coordinates (docs/model.md §2).

The box is ``B(γ) = L [[1, γ], [0, 1]]``. Particles are stored in *fractional*
coordinates ``s`` (never wrapped, so ``s`` is also the unwrapped trajectory), the lab
position is ``r = B(γ) s`` and the non-affine position of the paper's Eq. 7 is
``r̃ = r − γ y e_x = L s``. With this choice the affine term of the equation of motion
disappears: ``ζ B ds/dt = F(B s)``.

Minimum image. :func:`minimum_image` wraps the fractional y separation first and then
the *real* x separation, which is the Lees–Edwards convention: the image across the y
boundary is shifted by ``γ L`` in x. It agrees with jax-md's
``space.periodic_general(B(γ), fractional_coordinates=True)`` for every pair closer than
``L (1 − |γ|) / 2`` and, unlike a per-component fractional wrap, always returns the
nearest image in x. A tilted box equals Lees–Edwards for ``|γ| ≤ 1/2``; beyond that use
:func:`remap` (γ → γ − round(γ)), which changes the description but not the lattice.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
from jamshear._jaxmd import space as jmd_space

Array = jnp.ndarray

MAX_ABS_STRAIN = 0.5


def sheared_box(L, gamma) -> Array:
    """Box matrix ``B(γ) = L [[1, γ], [0, 1]]``.

    Args:
      L: box side, shape ``(...)``.
      gamma: shear strain, shape ``(...)``.
    Returns:
      ``(..., 2, 2)`` array.
    """
    L = jnp.asarray(L)
    gamma = jnp.asarray(gamma)
    L, gamma = jnp.broadcast_arrays(L, gamma)
    one = jnp.ones_like(L)
    zero = jnp.zeros_like(L)
    row0 = jnp.stack([one, gamma], axis=-1)
    row1 = jnp.stack([zero, one], axis=-1)
    return L[..., None, None] * jnp.stack([row0, row1], axis=-2)


def to_real(s, L, gamma) -> Array:
    """Lab coordinates ``r = B(γ) s``: ``x = L (s_x + γ s_y)``, ``y = L s_y``.

    Args:
      s: fractional coordinates ``(..., N, 2)``.
      L, gamma: shape ``(...)`` (one value per sample).
    """
    L = jnp.asarray(L)[..., None]
    gamma = jnp.asarray(gamma)[..., None]
    x = L * (s[..., 0] + gamma * s[..., 1])
    y = L * s[..., 1]
    return jnp.stack([x, y], axis=-1)


def to_fractional(r, L, gamma) -> Array:
    """Inverse of :func:`to_real`: ``s = B(γ)⁻¹ r``. Shapes as in :func:`to_real`."""
    L = jnp.asarray(L)[..., None]
    gamma = jnp.asarray(gamma)[..., None]
    sy = r[..., 1] / L
    sx = r[..., 0] / L - gamma * sy
    return jnp.stack([sx, sy], axis=-1)


def to_nonaffine(s, L) -> Array:
    """Non-affine position ``r̃ = r − γ y e_x = L s`` (paper Eq. 7), shape of ``s``."""
    return jnp.asarray(L)[..., None, None] * s


def wrap_real(r, L) -> Array:
    """Real coordinates at γ = 0 wrapped into ``[0, L)²``."""
    L = jnp.asarray(L)[..., None, None]
    return jnp.mod(r, L)


def minimum_image(ds, L, gamma) -> Array:
    """Lees–Edwards minimum-image separation from fractional separations.

    ``ds_y ← ds_y − round(ds_y)``; ``u = ds_x + γ ds_y``; ``u ← u − round(u)``;
    returns ``dr = L (u, ds_y)`` so that ``|dx|, |dy| ≤ L/2``.

    Args:
      ds: fractional separations ``s_i − s_j``, shape ``(..., 2)``.
      L, gamma: broadcastable against ``ds[..., 0]``.
    Returns:
      real separations ``(..., 2)``.
    """
    dx, dy = minimum_image_xy(ds[..., 0], ds[..., 1], L, gamma)
    return jnp.stack([dx, dy], axis=-1)


def minimum_image_xy(dsx, dsy, L, gamma):
    """:func:`minimum_image` on separate components: ``(dx, dy)`` from ``(Δs_x, Δs_y)``,
    all of one shape (or broadcastable). The form the hot loops use (pair pass, list
    searches): nothing of shape ``(..., 2)`` is materialised."""
    dsy = dsy - jnp.round(dsy)
    u = dsx + gamma * dsy
    u = u - jnp.round(u)
    return L * u, L * dsy


def remap(s, gamma):
    """Re-map a strain beyond ±1/2 into ``[−1/2, 1/2]`` without moving any particle.

    ``B(γ) s = B(γ') s'`` with ``γ' = γ − round(γ)`` and ``s'_x = s_x + round(γ) s_y``.

    Returns:
      ``(s', γ')``.
    """
    n = jnp.round(jnp.asarray(gamma))
    s_new = s.at[..., 0].add(n[..., None] * s[..., 1])
    return s_new, gamma - n


class ShearedSpace(NamedTuple):
    """jax-md space of a sheared box in fractional coordinates; pass ``box=`` per call."""

    displacement: callable
    shift: callable


def jax_md_space(L, gamma=0.0) -> ShearedSpace:
    """jax-md ``periodic_general`` space for ``B(γ)`` with fractional coordinates.

    ``displacement(s_a, s_b, box=sheared_box(L, γ'))`` evaluates separations in any
    other strain; this is how jax-md users drive a shearing box. jamshear's hot loop
    uses :func:`minimum_image` directly (same image for contact-range pairs, see module
    docstring) because it needs no per-call closure and wraps x after the tilt.
    """
    disp, shift = jmd_space.periodic_general(
        sheared_box(L, gamma), fractional_coordinates=True, wrapped=False
    )
    return ShearedSpace(disp, shift)

