"""Underdamped granular disks: SLLOD with normal contact damping, leapfrog (docs/model.md §9).

Equations (paper supplement, "Underdamped granular particles")::

    dr_i/dt = γ̇ y_i e_x + p_i/m,        dp_i/dt = −γ̇ p_{i,y} e_x + F_i,
    F_i = Σ_j [−U'(r_ij) − η v_ij⁽ⁿ⁾] Θ(d_ij − r_ij) r̂_ij,
    v_ij⁽ⁿ⁾ = (p_i/m − p_j/m + γ̇ y_ij e_x) · r̂_ij,

with ``p`` the peculiar (lab-frame, affine flow removed) momentum and ``y_ij`` the
minimum-image y separation, so a pair across the Lees–Edwards boundary sees the image's
streaming velocity ``± γ̇ L e_x``. Positions are fractional, ``r = B(γ) s``: since
``dr/dt = B ds/dt + γ̇ y e_x`` the SLLOD position equation is exactly ``ds/dt = B⁻¹ p/m``
(the streaming term is carried by the box, as in the overdamped code) and ``L s`` is the
non-affine trajectory of Eq. 7.

Update (kick–drift leapfrog; state ``s_n, p_{n−½}``; ``γ_n = γ0 sin θ_n``,
``γ̇_n = γ0 ω cos θ_n``, ``γ_{n+½} = γ0 sin θ_{n+½}``)::

    p̂_n       = p_{n−½} + ½Δt [F(s_n, p_{n−½}) − γ̇_n p_{y,n−½} e_x]     (predictor)
    F_n       = F_c(s_n) + F_d(s_n, p̂_n)                                (damping at p̂_n)
    p_{y,n+½} = p_{y,n−½} + Δt F_{y,n}
    p_{x,n+½} = p_{x,n−½} + Δt F_{x,n} − Δt γ̇_n (p_{y,n−½} + p_{y,n+½})/2
    s_{n+1}   = s_n + Δt B(γ_{n+½})⁻¹ p_{n+½}/m

The predictor makes the velocity-dependent damping force second order (p̂_n = p_n +
O(Δt²)); without damping (η = 0) it is skipped and the scheme is the plain, time-reversible
Störmer–Verlet/SLLOD leapfrog. For a free particle at constant γ̇ it reproduces straight
lab-frame lines exactly (tested). ``p_n = (p_{n−½} + p_{n+½})/2``.

Stress at t_n (what the runner integrates for G', G'')::

    σ = (1/L²) Σ_{i<j} x_ij y_ij [U'(r_ij) + η v_ij⁽ⁿ⁾] Θ/r_ij − (1/L²) Σ_i p_{x,i} p_{y,i}/m

i.e. Eq. 6 plus the dissipative pair term (the damping force's virial, positive for
γ̇ > 0) plus the kinetic term. With it the continuous dynamics obeys exactly
``d(U + K)/dt = γ̇ L² σ − η Σ_contacts (v⁽ⁿ⁾)²``, which is the per-step energy flow
returned in ``diag``: work ``L² σ_n γ̇_n Δt``, dissipation ``Δt η Σ (v⁽ⁿ⁾)²`` and
``K_n = Σ |p_n|²/2m``. Units: k = d0 = 1, m = 1 so t0 = √(m/k) is numerically τ0.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

from jamshear import energy as E
from jamshear import pairs as P
from jamshear import protocol as PR
from jamshear.checks import check_range
from jamshear.dynamics.overdamped import (ListParams, StepAux, Stepper, System,
                                          rebuild_if_needed)

Array = jnp.ndarray


class UnderdampedState(NamedTuple):
    """One sample's state (a batch: a leading axis B on every field but ``step``)."""

    s: Array  # (N, 2) fractional coordinates at t_n, unwrapped
    pairs: P.PairList  # half pair list
    step: Array  # () int64, global step count n, shared
    p: Array  # (N, 2) peculiar momenta p_{n−½} (lab frame) [m d0/t0]


class KickDrift(NamedTuple):
    """One leapfrog step and what it measured at t_n (one sample or leading batch axes)."""

    s: Array  # (..., N, 2) s_{n+1}
    p: Array  # (..., N, 2) p_{n+½}
    sigma: Array  # (...) σ(t_n) incl. damping and kinetic parts [k]
    contact: Array  # (..., P) bool, pairs in contact at t_n
    dissipated: Array  # (...) Δt η Σ (v⁽ⁿ⁾)² [k d0²]
    kinetic: Array  # (...) K_n = Σ |p_n|²/2m [k d0²]


def restitution(mass: float = 1.0, k: float = 1.0, eta: float | None = None) -> float:
    """Normal restitution coefficient of a binary collision of equal disks.

    The overlap δ of two disks of mass m obeys ``μ δ̈ + η δ̇ + k δ = 0`` with the reduced
    mass ``μ = m/2`` while δ > 0 (the dashpot acts for the whole overlap, also where the
    net force turns attractive, as in F above). With ``ω0 = √(k/μ)`` and the damping
    ratio ``ζ̃ = η/(2√(μk)) = η/√(2mk)`` the contact lasts ``π/(ω0√(1−ζ̃²))`` and

        e = exp(−π ζ̃/√(1 − ζ̃²)),

    so η = √(mk) gives ζ̃ = 1/√2 and e = e^{−π} ≈ 0.0432 (paper: 0.043).
    """
    eta = math.sqrt(mass * k) if eta is None else eta
    z = eta / math.sqrt(2.0 * mass * k)
    if z >= 1.0:
        return 0.0  # overdamped contact: the disks do not separate with δ̇ < 0 before δ = 0
    return math.exp(-math.pi * z / math.sqrt(1.0 - z * z))


def kick_drift(s, p, pairs: P.PairList, L, k, gamma, gamma_dot, gamma_mid, dt: float,
               mass: float = 1.0, eta=1.0, predict: bool = True) -> KickDrift:
    """One SLLOD leapfrog step (module docstring) of ``(s_n, p_{n−½})``.

    Args:
      s, p: ``(..., N, 2)`` fractional positions and peculiar momenta.
      L, k, gamma (γ_n), gamma_dot (γ̇_n), gamma_mid (γ_{n+½}), eta: ``(...)`` or scalars.
      dt: time step [t0]; mass: particle mass [m].
      predict: evaluate the damping at the predictor p̂_n (False: at p_{n−½}, first order).
    """
    dr, r, du, _, contact = E.pair_terms(s, pairs, L, gamma, k)
    rhat = dr / r[..., None]
    n = s.shape[-2]
    gd = jnp.asarray(gamma_dot)
    eta_b = jnp.asarray(eta)[..., None]

    def scatter(fij):
        return E.scatter_add(fij, pairs.i, n) - E.scatter_add(fij, pairs.j, n)

    def normal_velocity(pp):
        vrel = (E.gather(pp, pairs.i) - E.gather(pp, pairs.j)) / mass
        vrel = vrel.at[..., 0].add(gd[..., None] * dr[..., 1])
        return jnp.where(contact, jnp.sum(vrel * rhat, axis=-1), 0.0)

    def shear_term(py):
        return jnp.stack([-gd[..., None] * py, jnp.zeros_like(py)], axis=-1)

    fc = (-du)[..., None] * rhat  # conservative force on i from j
    if predict:
        f0 = scatter(fc - (eta_b * normal_velocity(p))[..., None] * rhat)
        p_hat = p + 0.5 * dt * (f0 + shear_term(p[..., 1]))
    else:
        p_hat = p
    vn = normal_velocity(p_hat)
    fd_mag = eta_b * vn
    force = scatter(fc - fd_mag[..., None] * rhat)
    py_new = p[..., 1] + dt * force[..., 1]
    px_new = p[..., 0] + dt * force[..., 0] - dt * gd[..., None] * 0.5 * (p[..., 1] + py_new)
    p_new = jnp.stack([px_new, py_new], axis=-1)
    s_new = s + dt * E.fractional_velocity(p_new, L, gamma_mid, mass)

    p_n = 0.5 * (p + p_new)
    L2 = jnp.asarray(L) ** 2
    sigma_pair = jnp.sum(dr[..., 0] * dr[..., 1] * (du + fd_mag) / r, axis=-1)
    sigma_kin = -jnp.sum(p_n[..., 0] * p_n[..., 1], axis=-1) / mass
    sigma = (sigma_pair + sigma_kin) / L2
    dissipated = dt * jnp.asarray(eta) * jnp.sum(vn * vn, axis=-1)
    kinetic = 0.5 * jnp.sum(p_n * p_n, axis=(-1, -2)) / mass
    return KickDrift(s_new, p_new, sigma, contact, dissipated, kinetic)


def underdamped(n_step: int, dt_eff: float, lp: ListParams, mass: float = 1.0,
                eta: float | None = None) -> Stepper:
    """SLLOD leapfrog stepper with the strain ``γ_n = γ0 sin θ_n`` (module docstring).

    Args:
      n_step: steps per cycle; dt_eff: time step [t0 = √(m/k)], ω = 2π/(n_step dt_eff).
      lp: pair-list parameters; mass: m > 0.
      eta: normal damping η ≥ 0 (default √(m k) per sample, restitution e^{−π}).
    ``init(s, system, step=0, p=None)`` starts at rest in the co-moving frame (p = 0:
    particles move with the affine flow) unless ``p`` (p_{−½}) is given.
    """
    mass = check_range("mass", mass, 0.0, None, lo_open=True)
    if eta is not None:
        eta = check_range("eta", eta, 0.0, None)
    predict = eta is None or eta > 0.0
    omega = 2.0 * math.pi / (n_step * dt_eff)

    def init(s, system: System, step=0, p=None) -> UnderdampedState:
        s = jnp.asarray(s)
        step = jnp.asarray(step, jnp.int64)
        gamma = PR.strain(step, n_step, system.gamma0)
        pairs = lp.build(s, system.diameters, system.L, gamma)
        p = jnp.zeros_like(s) if p is None else jnp.asarray(p, s.dtype)
        return UnderdampedState(s, pairs, step, p)

    # one compilation per stepper, not per run (eager, the build's lax.map over the
    # samples was traced anew in every run); the overdamped steppers take their first
    # list from overdamped.measure_state instead
    init = jax.jit(init)

    def step(state: UnderdampedState, system: System, per_pair=()):
        g0 = system.gamma0
        gamma = PR.strain(state.step, n_step, g0)
        gamma_dot = PR.strain_rate(state.step, n_step, g0, omega)
        gamma_mid = PR.strain(state.step, n_step, g0, half=True)
        pairs, per_pair, rebuilt = rebuild_if_needed(state.pairs, state.s, system.diameters,
                                                     system.L, gamma, lp, per_pair)
        eta_s = jnp.sqrt(mass * system.k) if eta is None else eta
        out = kick_drift(state.s, state.p, pairs, system.L, system.k, gamma, gamma_dot,
                         gamma_mid, dt_eff, mass, eta_s, predict)
        work = out.sigma * system.L**2 * gamma_dot * dt_eff
        diag = jnp.stack([work, out.dissipated, out.kinetic], axis=-1)
        new = UnderdampedState(out.s, pairs, state.step + 1, out.p)
        return new, StepAux(out.sigma, out.contact, rebuilt, diag), per_pair

    return Stepper(init, step)


def from_config(n_step: int, dt_eff: float, lp: ListParams, config) -> Stepper:
    """Factory used by :func:`jamshear.oscillatory.run`: m = 1, η = √(m k) (RunConfig has no
    mass/eta fields yet; ``config.zeta`` is unused by this dynamics)."""
    mass = float(getattr(config, "mass", 1.0))
    eta = getattr(config, "eta", None)
    return _cached(int(n_step), float(dt_eff), lp, mass, None if eta is None else float(eta))


@functools.lru_cache(maxsize=16)
def _cached(n_step, dt_eff, lp, mass, eta) -> Stepper:
    """One :class:`Stepper` per parameters (the engine keys its compiled chunks on it)."""
    return underdamped(n_step, dt_eff, lp, mass=mass, eta=eta)
