"""Athermal quasi-static (AQS) oscillatory shear (docs/model.md §11; the ω → 0 limit).

Protocol. Strain steps along ``γ_m = γ0 sin θ_m``, ``θ_m = 2π m / M`` (``M`` steps per
cycle), for ``n_c`` cycles, starting from the packing minimised at γ = 0. One step:

1. affine step of the box at fixed fractional coordinates, ``B(γ_m) → B(γ_{m+1})``
   (``s`` unchanged, so every particle moves with the affine field ``Δγ y e_x``);
2. energy minimisation at ``γ_{m+1}`` in the sheared box to ``max_i |F_i| ≤ ftol``.
   The minimiser works on lab-frame forces ``F = −∂U/∂r`` and moves the fractional
   coordinates by ``B⁻¹ Δr`` (FIRE: ``shift(s, Δr) = s + B⁻¹ Δr``; L-BFGS: on
   ``r = B s`` with the energy ``U(B⁻¹ r)``), so the non-affine position ``L s`` is
   unwrapped, as in the dynamics.

Observables at the minimised states (``σ_m`` Eq. 6, contacts, positions) feed the same
analysis as the dynamics: ``G'_n, G''_n`` from :func:`jamshear.analysis.moduli.harmonics`
of ``σ(θ_m)`` over a cycle (rectangle rule on the strain-step grid), Fourier
coefficients of ``L s(θ_m)`` (:func:`jamshear.analysis.fourier.coefficients`), states
from stroboscopic positions at cycle ends (γ = 0), ``N_cc`` from contact toggles between
consecutive minimised states. Energy bookkeeping is exact: the affine step does work
``W_m = U(s_m, γ_{m+1}) − U(s_m, γ_m)``, the minimisation dissipates
``D_m = U(s_m, γ_{m+1}) − U(s_{m+1}, γ_{m+1}) ≥ 0``; per cycle ``ΣW − ΣD`` is the change
of the potential energy. The loop area ``L² ∮ σ dγ`` (trapezoid over the closed polygon
of minimised states, ``aqs/dissipated``) equals ``π γ0² G'' L²`` up to O(1/M²).

What G'' means here: no time scale exists, so a non-zero ``G''`` is pure hysteresis —
the σ(γ) branch on the way up differs from the way down because the minimum followed
jumps (contact changes, plastic rearrangements). In a reversible (linear, no contact
change) loop σ is a single-valued function of γ and ``G''`` vanishes to the accuracy
of the minimisation. See docs/aqs.md.

Minimisers (measured in benchmarks/bench_aqs_minimizers.py, docs/aqs.md): jax-md FIRE
(default) and optax L-BFGS. Both run per sample in a jitted ``while_loop`` (vmapped over
samples) on a fixed pair list; a segment ends when the shear-aware rebuild test
(:func:`jamshear.pairs.needs_rebuild`) fails, the list is rebuilt and minimisation
resumes, so no contact is ever missed.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jamshear import energy as E
from jamshear import pairs as P
from jamshear.checks import ParameterError, check_range, require_x64
from jamshear.dynamics.overdamped import ListParams, System, maybe_rebuild
from jamshear.io import Packings, packing_hash
from jamshear.minimize import fire_minimize
from jamshear.protocol import check_gamma0, phase, strain
from jamshear.result import RunResult
from jamshear.space import to_fractional, to_real

Array = jnp.ndarray
MINIMIZERS = ("fire", "lbfgs")


class AQSState(NamedTuple):
    """One sample between strain steps (a minimised state)."""

    s: Array  # (N, 2) fractional coordinates, unwrapped
    pairs: P.PairList  # half pair list valid at (s, gamma)
    prev_contact: Array  # (P,) bool, contacts of this state
    toggles: Array  # (P,) int32, contact-state changes since the cycle start
    energy: Array  # () U at this state [k d0²]
    gamma: Array  # () strain of this state


class StepOut(NamedTuple):
    """What one strain step measured at its minimised state."""

    sigma: Array  # () shear stress [k]
    energy: Array  # () [k d0²]
    work: Array  # () affine work W_m [k d0²]
    dissipated: Array  # () D_m [k d0²]
    max_force: Array  # () max |F| reached [k d0]
    iterations: Array  # () minimiser iterations
    z_mean: Array  # () mean contacts per particle
    s: Array  # (N, 2)


class AQSConfig(NamedTuple):
    """Static parameters of the compiled cycle (hashable)."""

    minimizer: str
    ftol: float
    max_iter: int  # minimiser iterations per strain step
    lp: ListParams


# ------------------------------------------------------------------ minimisers


def _system(L, diameters, k):
    one = jnp.ones_like(L)
    return System(L, diameters, 0.0 * one, k * one, one)


def _fire(s, pairs, L, gamma, k, cfg: AQSConfig, budget):
    """jax-md FIRE at fixed γ until max|F| ≤ ftol, the list goes stale or ``budget``
    iterations are used. Positions are ``s``; forces lab frame; shift by ``B⁻¹ Δr``."""
    def force(x, **_):
        return E.forces(x, pairs, L, gamma, k)

    def shift(x, dr, **_):
        return x + E.fractional_velocity(dr, L, gamma)

    def stale(x):
        return P.needs_rebuild(pairs, x, L, gamma, cfg.lp.r_cut, cfg.lp.skin)

    st, n = fire_minimize(force, shift, s, cfg.ftol, budget, stale)
    return st.position, n


def _lbfgs(s, pairs, L, gamma, k, cfg: AQSConfig, budget):
    """optax L-BFGS (memory 10, zoom line search) on ``U(B⁻¹ r)`` over lab ``r``."""
    import optax

    def fun(r):
        return E.energy(to_fractional(r, L, gamma), pairs, L, gamma, k)

    opt = optax.lbfgs()
    vg = optax.value_and_grad_from_state(fun)

    def cond(c):
        r, state, n = c
        g = optax.tree.get(state, "grad")
        stale = P.needs_rebuild(pairs, to_fractional(r, L, gamma), L, gamma,
                                cfg.lp.r_cut, cfg.lp.skin)
        return ((n == 0) | (jnp.max(jnp.abs(g)) > cfg.ftol)) & (n < budget) & ~stale

    def body(c):
        r, state, n = c
        v, g = vg(r, state=state)
        upd, state = opt.update(g, state, r, value=v, grad=g, value_fn=fun)
        return optax.apply_updates(r, upd), state, n + 1

    r0 = to_real(s, L, gamma)
    r, _, n = jax.lax.while_loop(cond, body, (r0, opt.init(r0), jnp.zeros((), jnp.int32)))
    return to_fractional(r, L, gamma), n


def minimize(s, pairs, per_pair, L, diameters, gamma, k, cfg: AQSConfig):
    """Minimise a batch ``s (S, N, 2)`` at strains ``gamma (S,)``, rebuilding the
    lists whenever one goes stale (the minimiser itself runs per sample, vmapped).

    Returns ``(s, pairs, per_pair, max|F| (S,), iterations (S,))``; per-pair arrays
    follow their pairs across rebuilds (:func:`jamshear.pairs.carry_over`).
    """
    system = _system(L, diameters, k)
    seg = jax.vmap(_fire if cfg.minimizer == "fire" else _lbfgs,
                   in_axes=(0, 0, 0, 0, 0, None, 0))
    kk = k * jnp.ones_like(L)

    def fmax(s, pairs):
        return jnp.max(jnp.abs(E.forces(s, pairs, L, gamma, k)), axis=(-1, -2))

    def cond(c):
        s, pairs, _, n = c
        return jnp.any((fmax(s, pairs) > cfg.ftol) & (n < cfg.max_iter))

    def body(c):
        s, pairs, per_pair, n = c
        pairs, per_pair, _ = maybe_rebuild(pairs, s, system, gamma, cfg.lp, per_pair)
        live = (fmax(s, pairs) > cfg.ftol) & (n < cfg.max_iter)
        s, m = seg(s, pairs, L, gamma, kk, cfg, jnp.where(live, cfg.max_iter - n, 0))
        return s, pairs, per_pair, n + jnp.where(live, jnp.maximum(m, 1), 0)

    pairs, per_pair, _ = maybe_rebuild(pairs, s, system, gamma, cfg.lp, per_pair)
    n0 = jnp.zeros(L.shape, jnp.int32)
    s, pairs, per_pair, n = jax.lax.while_loop(cond, body, (s, pairs, tuple(per_pair), n0))
    pairs, per_pair, _ = maybe_rebuild(pairs, s, system, gamma, cfg.lp, per_pair)
    return s, pairs, per_pair, fmax(s, pairs), n


# ------------------------------------------------------------------ one strain step


def strain_step(state: AQSState, gamma_new, L, diameters, k, cfg: AQSConfig):
    """Affine step of a batch to ``gamma_new (S,)`` and minimisation (module docstring)."""
    system = _system(L, diameters, k)
    per = (state.prev_contact, state.toggles)
    pairs, per, _ = maybe_rebuild(state.pairs, state.s, system, gamma_new, cfg.lp, per)
    u_affine = E.energy(state.s, pairs, L, gamma_new, k)
    s, pairs, (prev, tog), fm, n = minimize(state.s, pairs, per, L, diameters, gamma_new,
                                            k, cfg)
    u = E.energy(s, pairs, L, gamma_new, k)
    contact = E.contact_mask(s, pairs, L, gamma_new)
    tog = tog + (contact != prev).astype(tog.dtype)
    sigma = E.shear_stress(s, pairs, L, gamma_new, k)
    z = jnp.mean(E.contacts_per_particle(contact, pairs, s.shape[-2]), axis=-1)
    new = AQSState(s, pairs, contact, tog, u, jnp.asarray(gamma_new, s.dtype))
    out = StepOut(sigma, u, u_affine - state.energy, u_affine - u, fm, n, z, s)
    return new, out


def _cycle(state, gammas, L, diameters, k, cfg):
    """Scan of :func:`strain_step` over ``gammas (M, S)``; outputs have a leading M."""
    def body(st, g):
        return strain_step(st, g, L, diameters, k, cfg)

    return jax.lax.scan(body, state, gammas)


_cycle_jit = jax.jit(_cycle, static_argnums=(5,))


def _initial(s, diameters, L, k, cfg):
    zero = jnp.zeros_like(L)
    pairs = cfg.lp.build(s, diameters, L, zero)
    z = jnp.zeros(pairs.i.shape, bool)
    s, pairs, _, fm, _ = minimize(s, pairs, (z, z.astype(jnp.int32)), L, diameters, zero,
                                  k, cfg)
    contact = E.contact_mask(s, pairs, L, zero)
    u = E.energy(s, pairs, L, zero, k)
    sigma = E.shear_stress(s, pairs, L, zero, k)
    state = AQSState(s, pairs, contact, jnp.zeros(contact.shape, jnp.int32), u, zero)
    return state, sigma, fm


_initial_jit = jax.jit(_initial, static_argnums=(4,))


# ------------------------------------------------------------------ host driver


def _rebuild_state(state: AQSState, diameters, L, lp: ListParams) -> AQSState:
    """Re-allocate the pair lists with ``lp.capacity`` (overflow), keeping per-pair data."""
    new = lp.build(state.s, diameters, L, state.gamma, jit=True)
    n = state.s.shape[-2]
    return state._replace(
        pairs=new,
        prev_contact=P.carry_over(state.pairs, new, state.prev_contact, n, fill=False),
        toggles=P.carry_over(state.pairs, new, state.toggles, n, fill=0))


def run_aqs(packings: Packings, gamma0, cycles: int, *, steps_per_cycle: int = 200,
            K: int = 5, ftol: float = 1e-12, minimizer: str = "fire",
            max_iter: int = 200_000, skin: float = 0.3, k: float = 1.0, m_max: int = 4,
            d_c: float = 1e-4, record_cycles: int | None = None, progress: bool = False,
            meta: dict | None = None) -> RunResult:
    """AQS oscillatory shear of a batch of packings (module docstring).

    Args:
      packings: S relaxed packings at γ = 0.
      gamma0: strain amplitude, scalar or ``(S,)``, 0 < γ0 ≤ 0.5.
      cycles: number of cycles n_c ≥ 1.
      steps_per_cycle: strain steps M per cycle (≥ 8; ``Δγ_max = 2π γ0 / M``).
      K: harmonics n = 1..K (K < M/2).
      ftol: minimisation tolerance on max |F| [k d0].
      minimizer: ``"fire"`` (jax-md, default) or ``"lbfgs"`` (optax).
      max_iter: minimiser iterations allowed per strain step (raise if exceeded).
      record_cycles: last cycles whose per-step positions go to ``trajectory/`` (≤ 2).
    Returns:
      a :class:`jamshear.RunResult` with the fields of :func:`jamshear.run` (those
      meaningful here) plus ``aqs_…`` (docs/aqs.md); write it with
      :func:`jamshear.write_run`.
    """
    require_x64()
    S, N = packings.n_samples, packings.n_particles
    g0 = np.broadcast_to(np.asarray(gamma0, np.float64), (S,)).copy()
    check_gamma0(g0, positive=True)
    cycles = check_range("cycles", cycles, 1, None, integer=True)
    M_ = check_range("steps_per_cycle", steps_per_cycle, 8, None, integer=True)
    K = check_range("K", K, 1, (M_ - 1) // 2, integer=True)
    ftol = check_range("ftol", ftol, 0.0, None, lo_open=True)
    check_range("max_iter", max_iter, 1, None, integer=True)
    check_range("skin", skin, 0.0, 5.0, lo_open=True)
    check_range("k", k, 0.0, None, lo_open=True)
    if minimizer not in MINIMIZERS:
        raise ParameterError(f"minimizer={minimizer!r} is not one of {MINIMIZERS}")
    rc = min(2, cycles) if record_cycles is None else record_cycles
    rc = check_range("record_cycles", rc, 0, cycles, integer=True)

    L = jnp.asarray(packings.box_size)
    diam = jnp.asarray(packings.diameters)
    s0 = jnp.asarray(packings.positions / packings.box_size[:, None, None])
    r_cut = float(np.max(packings.diameters))
    cap = P.suggest_capacity(P.count_candidates(s0, L, 0.0, r_cut + skin, diam, skin))
    cfg = AQSConfig(minimizer, float(ftol), int(max_iter), ListParams(r_cut, skin, cap))
    theta = np.asarray(phase(np.arange(M_), M_))
    # γ_{m+1}, (M, S); the phase is taken mod M, so the cycle closes exactly at γ = 0
    gam = strain(jnp.arange(1, M_ + 1)[:, None], M_, g0[None, :])

    while True:
        state, sigma0, fm0 = _initial_jit(s0, diam, L, k, cfg)
        if not bool(jnp.any(state.pairs.overflow)):
            break
        cfg = cfg._replace(lp=cfg.lp._replace(capacity=P.suggest_capacity(state.pairs.count)))
    _check_converged(fm0, cfg, "the initial minimisation")

    sig = np.full((S, cycles, M_), np.nan)
    Gn = np.full((S, cycles, K), np.nan)
    Gppn = np.full((S, cycles, K), np.nan)
    strobe = np.full((S, cycles + 1, N, 2), np.nan)
    potential = np.full((S, cycles + 1), np.nan)
    work = np.full((S, cycles), np.nan)
    diss = np.full((S, cycles), np.nan)
    iters = np.zeros((S, cycles), np.int64)
    fmax = np.asarray(fm0).copy()
    traj = np.full((S, rc * M_, N, 2), np.nan)
    traj_sig = np.full((S, rc * M_), np.nan)
    traj_z = np.full((S, rc * M_), np.nan)
    strobe[:, 0] = np.asarray(L[:, None, None] * state.s)
    potential[:, 0] = np.asarray(state.energy)
    prev_sigma, prev_s = np.asarray(sigma0), np.asarray(state.s)
    prev_z = np.asarray(jnp.mean(E.contacts_per_particle(state.prev_contact, state.pairs, N), -1))
    from jamshear.analysis import moduli as MOD

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=cycles, unit="cycle", dynamic_ncols=True, desc="AQS")
    for c in range(cycles):
        start = state._replace(toggles=jnp.zeros_like(state.toggles))
        while True:
            state, out = _cycle_jit(start, gam, L, diam, k, cfg)
            out = jax.tree.map(lambda x: jnp.moveaxis(x, 0, 1), out)
            if not bool(jnp.any(state.pairs.overflow)):
                break
            lp = cfg.lp._replace(capacity=max(P.suggest_capacity(state.pairs.count),
                                              cfg.lp.capacity + 256))
            cfg = cfg._replace(lp=lp)
            start = _rebuild_state(start, diam, L, lp)
        out = jax.tree.map(np.asarray, out)
        _check_converged(out.max_force, cfg, f"cycle {c + 1}")
        fmax = np.maximum(fmax, out.max_force.max(axis=1))
        # σ on the grid θ_m, m = 0..M−1: the state at θ_0 is the previous cycle's end
        sig[:, c] = np.concatenate([prev_sigma[:, None], out.sigma[:, :-1]], axis=1)
        g_n, gpp_n = MOD.harmonics(jnp.asarray(sig[:, c]), jnp.asarray(g0), K)
        Gn[:, c], Gppn[:, c] = np.asarray(g_n), np.asarray(gpp_n)
        strobe[:, c + 1] = np.asarray(L)[:, None, None] * out.s[:, -1]
        potential[:, c + 1] = out.energy[:, -1]
        work[:, c], diss[:, c] = out.work.sum(1), out.dissipated.sum(1)
        iters[:, c] = out.iterations.sum(1)
        j = c - (cycles - rc)
        if j >= 0:
            s_grid = np.concatenate([prev_s[:, None], out.s[:, :-1]], axis=1)
            traj[:, j * M_:(j + 1) * M_] = np.asarray(L)[:, None, None, None] * s_grid
            traj_sig[:, j * M_:(j + 1) * M_] = sig[:, c]
            traj_z[:, j * M_:(j + 1) * M_] = np.concatenate(
                [prev_z[:, None], out.z_mean[:, :-1]], axis=1)
        if c == cycles - 1:
            last_s = np.concatenate([prev_s[:, None], out.s[:, :-1]], axis=1)
        prev_sigma, prev_s, prev_z = out.sigma[:, -1], out.s[:, -1], out.z_mean[:, -1]
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()

    return _results(locals())


def _check_converged(fm, cfg: AQSConfig, where: str):
    fm = np.asarray(fm)
    if np.any(fm > cfg.ftol):
        raise RuntimeError(
            f"AQS minimisation did not reach max|F| ≤ {cfg.ftol:g} in {where} within "
            f"max_iter={cfg.max_iter} (max|F| = {fm.max():.3g}); increase max_iter or ftol")


def _results(v: dict) -> RunResult:
    from jamshear.analysis import fourier as F
    from jamshear.runfile import assemble

    pk, g0, M_, K, cfg, cycles = v["packings"], v["g0"], v["M_"], v["K"], v["cfg"], v["cycles"]
    L = np.asarray(pk.box_size)
    state = v["state"]
    R, a, b = F.coefficients(jnp.asarray(L[:, None, None, None] * v["last_s"]), K)
    sig_last = v["sig"][:, -1]
    gam_grid = np.asarray(strain(np.arange(M_)[None, :], M_, g0[:, None]))
    loop = 0.5 * (v["sig"] + np.roll(v["sig"], -1, axis=-1)) * (
        np.roll(gam_grid, -1, axis=-1) - gam_grid)[:, None, :]
    data = {
        "G_storage_n_cycle": v["Gn"], "G_loss_n_cycle": v["Gppn"],
        "strobe_positions": v["strobe"],
        "fourier/R": np.asarray(R), "fourier/a": np.asarray(a), "fourier/b": np.asarray(b),
        "contact_toggles": np.asarray(state.toggles),
        "pair_i": np.asarray(state.pairs.i), "pair_j": np.asarray(state.pairs.j),
        "final_positions": L[:, None, None] * np.asarray(state.s),
        "trajectory/positions": v["traj"], "trajectory/sigma": v["traj_sig"],
        "trajectory/theta": np.tile(v["theta"], v["rc"]), "trajectory/z_mean": v["traj_z"],
        "energy/work": v["work"], "energy/dissipated": v["diss"],
        "energy/potential": v["potential"],
        "aqs/sigma": sig_last, "aqs/gamma": gam_grid, "aqs/theta": v["theta"],
        "aqs/sigma_cycle": v["sig"],
        "aqs/dissipated": np.sum(loop, axis=-1) * (L**2)[:, None],
        "aqs/iterations": v["iters"], "aqs/max_force": v["fmax"],
    }
    attrs = {
        "protocol": "aqs", "dynamics": "aqs", "omega": 0.0,
        "steps_per_cycle": M_, "cycles": cycles, "K": K, "ftol": cfg.ftol,
        "minimizer": {"fire": "jax-md FIRE", "lbfgs": "optax L-BFGS"}[cfg.minimizer],
        "max_iter": cfg.max_iter, "k": float(v["k"]), "d_c": v["d_c"], "m_max": v["m_max"],
        "skin": cfg.lp.skin, "pair_capacity": cfg.lp.capacity, "record_cycles": v["rc"],
        "record_phases": M_, "packing_hash": packing_hash(pk),
    }
    return assemble(data, attrs, pk, g0, v["meta"])
