"""Gradients through the simulator (issue 5, Deliver 3; docs/model.md §10–12).

Two differentiable pipelines, both pure JAX functions of arrays (jit / grad / vmap):

1. **A short oscillatory run** (:func:`run_moduli`, :func:`storage_modulus`): the
   overdamped Euler scheme of :mod:`jamshear.dynamics.overdamped`,
   ``s_{n+1} = s_n + Δt_eff B(γ_n)⁻¹ F(B(γ_n) s_n)/ζ``, ``γ_n = γ0 sin θ_n``, for
   ``cycles`` cycles of ``n_step = ceil(2π/(ωΔt))`` steps, and the last cycle's
   ``G' = (2/(n_step γ0)) Σ_n σ_n sin θ_n``, ``G'' = (2/(n_step γ0)) Σ_n σ_n cos θ_n``
   (paper Eqs. 4, 5 by the rectangle rule, σ measured before each step as in
   :func:`jamshear.oscillatory.run`). The pair list is *fixed* (no rebuild inside a
   differentiated program): build it with :func:`fixed_pairs` and a skin large enough
   for the whole run; the run returns the largest value of the shear-aware rebuild
   bound (:func:`jamshear.pairs.needs_rebuild`) over all steps, and :func:`storage_modulus`
   raises if it reached the skin. The time loop is a ``lax.scan`` over cycles whose body
   (a scan over the cycle's steps) is wrapped in ``jax.checkpoint``: reverse mode stores
   one state per cycle and recomputes a cycle during the backward pass, so memory is
   ``O(cycles · N + n_step · (N + P))`` instead of ``O(cycles · n_step · (N + P))``.

2. **A relaxed packing** (:func:`relax_implicit`, :func:`static_modulus_relaxed`): the
   minimum ``s*(θ)`` of ``U(s; diameters, L, k)`` by FIRE, differentiated by the implicit
   function theorem (``jax.lax.custom_root``): ``ds*/dθ = −H⁺ ∂²U/∂s∂θ`` with ``H⁺``
   the pseudo-inverse of the dense Hessian (translations and rattlers have zero modes,
   and the right-hand side has no component along them). No FIRE iteration is
   differentiated. Dense Hessian: intended for small packings (N ≲ 500).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jamshear import energy as E
from jamshear import pairs as P
from jamshear.analysis import linear as LIN
from jamshear.checks import ParameterError, check_range
from jamshear.protocol import phase, steps_per_cycle

Array = jnp.ndarray


class RunModuli(NamedTuple):
    G_storage: Array  # () G' of the last cycle [k]
    G_loss: Array  # () G'' of the last cycle [k]
    drift: Array  # () max over steps of the rebuild bound; must stay < skin [d0]


def fixed_pairs(s0, diameters, L, skin: float) -> P.PairList:
    """Half pair list of one sample ``s0 (N, 2)`` at γ = 0 with list radius
    ``max d + skin`` (host helper; capacity in multiples of 256 so that small changes
    of the pair count do not trigger recompilation; never overflows)."""
    r_list = float(np.max(diameters)) + float(skin)
    cap = P.suggest_capacity(P.count_candidates(jnp.asarray(s0), L, 0.0, r_list))
    return P.build(jnp.asarray(s0), jnp.asarray(diameters), L, 0.0, r_list, cap)


def _with_diameters(pairs: P.PairList, diameters) -> P.PairList:
    """Contact distances recomputed from ``diameters`` so that they are differentiated."""
    return pairs._replace(dij=0.5 * (diameters[pairs.i] + diameters[pairs.j]))


def run_moduli(s0, diameters, L, gamma0, k, pairs: P.PairList, *, n_step: int, cycles: int,
               dt_eff: float, zeta=1.0, skin: float = 0.3) -> RunModuli:
    """Overdamped oscillatory run of one sample on a fixed pair list (module docstring).

    Args:
      s0: fractional start positions ``(N, 2)`` (the packing at γ = 0).
      diameters: ``(N,)`` [d0]; L: box side [d0]; gamma0: strain amplitude; k: spring
        constant [k]; zeta: drag [ζ] — all differentiable.
      pairs: fixed list from :func:`fixed_pairs` (its ``s_ref``, ``gamma_ref`` are the
        reference of the rebuild bound).
      n_step, cycles: steps per cycle and cycles (static); dt_eff: time step [τ0].
      skin: the list's skin, only used for the returned bound (compare ``drift``).
    Returns:
      :class:`RunModuli` (scalars).
    """
    pl = _with_diameters(pairs, diameters)
    r_cut = jnp.max(diameters)
    theta = phase(jnp.arange(n_step), n_step)  # θ_n of docs/model.md §3
    sin_t, cos_t = jnp.sin(theta), jnp.cos(theta)
    del skin

    def step(carry, sc):
        s, ss, sc_sum, drift, w = carry
        sn, cs = sc
        gamma = gamma0 * sn
        force, sigma, _ = E.pair_pass(s, pl, L, gamma, k)
        bound = P.rebuild_drift(pl, jax.lax.stop_gradient(s), L, gamma, r_cut)
        drift = jnp.maximum(drift, jax.lax.stop_gradient(bound))
        s = s + dt_eff * E.fractional_velocity(force, L, gamma, zeta)
        return (s, ss + w * sigma * sn, sc_sum + w * sigma * cs, drift, w), None

    @jax.checkpoint
    def cycle(carry, c):
        s, ss, scs, drift = carry
        w = (c == cycles - 1).astype(s.dtype)
        (s, ss, scs, drift, _), _ = jax.lax.scan(step, (s, ss, scs, drift, w),
                                                 (sin_t, cos_t))
        return (s, ss, scs, drift), None

    zero = jnp.zeros((), s0.dtype)
    (_, ss, scs, drift), _ = jax.lax.scan(cycle, (s0, zero, zero, zero), jnp.arange(cycles))
    scale = 2.0 / (n_step * gamma0)
    return RunModuli(scale * ss, scale * scs, drift)


def storage_modulus(s0, diameters, L, gamma0, omega: float, k, cycles: int, dt: float,
                    pairs: P.PairList, *, zeta=1.0, skin: float = 0.3):
    """``G'`` of the last cycle of a short run (:func:`run_moduli`), differentiable in
    ``gamma0``, ``k``, ``L``, ``diameters``, ``s0``, ``zeta``. ``omega``, ``dt``, ``cycles``
    fix the schedule (``n_step = ceil(2π/(ωΔt))``, ``Δt_eff = 2π/(ω n_step)``).

    Outside a trace the pair-list bound is checked and :class:`ParameterError` raised if
    the fixed list would have needed a rebuild (increase ``skin`` of :func:`fixed_pairs`).
    """
    omega = check_range("omega", omega, 0.0, None, lo_open=True)
    dt = check_range("dt", dt, 0.0, None, lo_open=True)
    cycles = check_range("cycles", cycles, 1, None, integer=True)
    n_step = steps_per_cycle(omega, dt)
    out = _run_jit(s0, diameters, L, gamma0, k, pairs, n_step, cycles,
                   2 * np.pi / (omega * n_step), zeta)
    if not isinstance(out.drift, jax.core.Tracer) and float(out.drift) >= skin:
        raise ParameterError(
            f"the fixed pair list went stale (rebuild bound {float(out.drift):.3g} ≥ "
            f"skin={skin:g}): build it with a larger skin")
    return out.G_storage


def _run(s0, diameters, L, gamma0, k, pairs, n_step, cycles, dt_eff, zeta):
    return run_moduli(s0, diameters, L, gamma0, k, pairs, n_step=n_step, cycles=cycles,
                      dt_eff=dt_eff, zeta=zeta)


_run_jit = jax.jit(_run, static_argnums=(6, 7))


# ------------------------------------------------------------------ relaxed packings


def _fire_solve(grad_s, s, L, ftol, max_steps):
    """FIRE on ``r = L s`` (γ = 0) with forces ``−grad_s/L``; stops at max|F| ≤ ftol."""
    from jamshear.minimize import fire_minimize

    st, _ = fire_minimize(lambda x, **_: -grad_s(x / L) / L, lambda x, dx, **_: x + dx,
                          L * s, ftol, max_steps)
    return st.position / L


def _pinv_solve(matvec, y, rcond=1e-10):
    """``x = H⁺ y`` with the dense symmetric ``H`` of the linear map ``matvec``."""
    shape = y.shape
    n = y.size
    H = jax.vmap(lambda e: matvec(e.reshape(shape)).reshape(-1))(jnp.eye(n, dtype=y.dtype))
    lam, V = jnp.linalg.eigh(0.5 * (H + H.T))
    keep = lam > rcond * jnp.max(lam)
    c = jnp.where(keep, (V.T @ y.reshape(-1)) / jnp.where(keep, lam, 1.0), 0.0)
    return (V @ c).reshape(shape)


def relax_implicit(s_guess, diameters, L, pairs: P.PairList, k=1.0, *, ftol: float = 1e-13,
                   max_steps: int = 200_000):
    """Minimum ``s* (N, 2)`` of ``U(s)`` at γ = 0 reached by FIRE from ``s_guess``,
    differentiable in ``diameters``, ``L``, ``k`` by implicit differentiation
    (module docstring). ``pairs`` must contain every contact of the minimum (check
    with :func:`jamshear.pairs.needs_rebuild` against ``pairs.s_ref``)."""
    pl = _with_diameters(pairs, diameters)

    def grad_s(s):
        return jax.grad(E.energy)(s, pl, L, 0.0, k)

    def solve(f, x0):
        return _fire_solve(f, x0, jax.lax.stop_gradient(L), ftol, max_steps)

    return jax.lax.custom_root(grad_s, s_guess, solve, _pinv_solve)


def static_modulus_relaxed(s_guess, diameters, L, pairs: P.PairList, rattler, keep, k=1.0,
                           *, ftol: float = 1e-13):
    """``(G_static, s*)``: the linear-response static modulus
    (:func:`jamshear.analysis.linear.static_modulus`) at the minimum reached from
    ``s_guess``, differentiable through the relaxation. ``rattler (N,)`` and ``keep``
    come from :func:`jamshear.analysis.linear.prepare_pairs` at a nearby minimum."""
    s = relax_implicit(s_guess, diameters, L, pairs, k, ftol=ftol)
    return LIN.static_modulus(s, diameters, pairs, L, rattler, keep, 0.0, k), s


class Relaxed(NamedTuple):
    """A minimum and the (non-differentiable) structure it needs, from :func:`relaxed_state`."""

    s: Array  # (N, 2) fractional positions of the minimum
    pairs: P.PairList  # list with skin, built at s
    rattler: Array  # (N,) bool
    keep: Array  # (M,) int32, non-rattler indices


_fire_jit = jax.jit(lambda s, d, L, pl, k, ftol, n: _fire_solve(
    lambda x: jax.grad(E.energy)(x, _with_diameters(pl, d), L, 0.0, k), s, L, ftol, n),
    static_argnums=(5, 6))


def relaxed_state(s_guess, diameters, L, k=1.0, *, skin: float = 0.3, ftol: float = 1e-13,
                  max_steps: int = 200_000) -> Relaxed:
    """Host helper: minimise from ``s_guess`` (rebuilding the list until the minimum lies
    within its skin) and return the minimum with its pair list, rattlers and ``keep``
    for :func:`static_modulus_relaxed` (which then differentiates at this minimum)."""
    s = jnp.asarray(s_guess)
    d = jnp.asarray(diameters)
    for _ in range(100):
        pl = fixed_pairs(s, d, L, skin)
        s = _fire_jit(s, d, L, pl, k, float(ftol), int(max_steps))
        if not bool(P.needs_rebuild(pl, s, L, 0.0, float(jnp.max(d)), skin)):
            break
    else:
        raise RuntimeError("relaxed_state: the list went stale 100 times; raise skin")
    fm = float(jnp.max(jnp.abs(E.forces(s, _with_diameters(pl, d), L, 0.0, k))))
    if fm > ftol:
        raise RuntimeError(f"relaxed_state: max|F| = {fm:.3g} > ftol={ftol:g} after "
                           f"max_steps={max_steps}")
    _, _, ratt, keep = LIN.prepare_pairs(s, np.asarray(d), L)
    return Relaxed(s, pl, jnp.asarray(ratt), jnp.asarray(keep))
