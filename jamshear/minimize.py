"""The one FIRE set-up of jamshear (docs/model.md §3, §11): relaxation of packings, the
AQS minimisations and the differentiable relaxation all use :func:`fire_minimize`.

FIRE is jax-md's (:func:`jax_md.minimize.fire_descent`) with ``dt_start = 0.05``,
``dt_max = 0.4`` [τ0] (measured against optax L-BFGS in benchmarks/bench_minimize.py and
bench_aqs_minimizers.py; benchmarks/README.md). A run stops when ``max_i |F_i| ≤ ftol``
(any component), after ``max_steps`` iterations, or when ``stale(position)`` says that
the fixed pair list the forces use went stale (the caller rebuilds it and calls again).
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp
from jamshear._jaxmd import minimize as jmd_minimize

FIRE_PARAMS = {"dt_start": 0.05, "dt_max": 0.4}  # [τ0]


def fire(force: Callable, shift: Callable):
    """jax-md FIRE ``(init, apply)`` with :data:`FIRE_PARAMS`; ``force(x, **kw)`` gives
    lab-frame forces, ``shift(x, dr, **kw)`` moves positions by a lab-frame ``dr``."""
    return jmd_minimize.fire_descent(force, shift, **FIRE_PARAMS)


def fire_minimize(force: Callable, shift: Callable, x0, ftol, max_steps,
                  stale: Callable | None = None):
    """FIRE from ``x0`` until ``max|F| ≤ ftol``, ``max_steps`` iterations, or
    ``stale(position)`` (traceable: a ``lax.while_loop``, one sample).

    Returns ``(state, n)``: the jax-md ``FireDescentState`` (``.position``, ``.force``)
    and the iterations used (int32)."""
    init, apply = fire(force, shift)

    def cond(c):
        st, n = c
        go = (jnp.max(jnp.abs(st.force)) > ftol) & (n < max_steps)
        return go if stale is None else go & ~stale(st.position)

    return jax.lax.while_loop(cond, lambda c: (apply(c[0]), c[1] + 1),
                              (init(x0), jnp.zeros((), jnp.int32)))
