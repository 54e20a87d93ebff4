"""Cyclic contact changes N_cc and the contact number along a cycle (docs/model.md §7).

Supplement "Cyclic contact changes": ``N_cc`` is the number of events in the last cycle
in which a contact opens and closes again (or closes and opens again). The engine
counts, per pair of its half list, the number of contact-state changes ``toggles`` during
the last cycle (:func:`update_toggles`); a pair whose state changes twice made one such
event, so ``N_cc = Σ_pairs ⌊toggles / 2⌋``. A pair that changes once (a contact made or
lost for good) is not cyclic and does not count.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jamshear import energy
from jamshear.pairs import PairList

Array = jnp.ndarray


def update_toggles(toggles, contact_before, contact_after):
    """Add one to ``toggles (..., P)`` where the contact state of a pair changed."""
    return toggles + (jnp.asarray(contact_before) != jnp.asarray(contact_after)).astype(
        jnp.asarray(toggles).dtype)


def n_cc(toggles):
    """``N_cc = Σ_pairs ⌊toggles/2⌋``: ``toggles (..., P)`` int → ``(...)`` int."""
    t = jnp.asarray(toggles)
    return jnp.sum(t // 2, axis=-1)


def z_of_theta(s_theta, pairs: PairList, L, gamma_theta, remove_rattlers: bool = True):
    """Contact number ``z(θ)`` along a trajectory.

    Args:
      s_theta: fractional positions ``(T, ..., N, 2)`` at phases ``θ_t``.
      pairs: half pair list valid along the trajectory (batch axes ``...``).
      L: ``(...)``; gamma_theta: strains ``γ(θ_t)``, ``(T,)`` or ``(T, ...)``.
      remove_rattlers: ``z = 2 N_c/(N − N_r)`` over non-rattlers (as
        :func:`jamshear.energy.contact_number`) if True, else ``2 N_c / N`` over all.
    Returns:
      ``(T, ...)``.
    """
    n = jnp.shape(s_theta)[-2]

    def one(s, g):
        g = jnp.broadcast_to(jnp.asarray(g), jnp.shape(L))
        c = energy.contact_mask(s, pairs, L, g)
        if remove_rattlers:
            return energy.contact_number(c, pairs, n)[0]
        return 2.0 * jnp.sum(c, axis=-1) / n

    return jax.lax.map(lambda x: one(*x), (jnp.asarray(s_theta), jnp.asarray(gamma_theta)))
