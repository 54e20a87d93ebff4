"""Jammed bidisperse packings by slow compression with relaxation (docs/model.md §3).

Protocol: N/2 disks of diameter d0 and N/2 of d0/1.4 at random positions at a low
packing fraction ``phi_start`` (default 0.80); the box is rescaled affinely in steps
of ``Δφ`` (``dphi_far`` far from jamming, ``dphi`` ≤ 1e-3 from ``phi_near`` = 0.83 on),
relaxing with FIRE after every step to max |F| < ``ftol_step``; the target φ is finished
with a minimisation to max |F| ≤ ``ftol`` (default 1e-13 k d0). Minimisation runs at
γ = 0 in real coordinates (the box is square there), vmapped over samples.

Minimiser: jax-md's FIRE (:func:`jamshear.minimize.fire_minimize`) — measured against
optax L-BFGS in ``benchmarks/bench_minimize.py`` (see ``benchmarks/README.md``).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jamshear._jaxmd import space as jmd_space

from jamshear import energy as E
from jamshear import pairs as P
from jamshear.checks import ParameterError, check_n_particles, check_range, require_x64
from jamshear.io import Packings
from jamshear.minimize import fire_minimize

SIZE_RATIO = 1.4


def bidisperse_diameters(n: int, d0: float = 1.0, ratio: float = SIZE_RATIO) -> np.ndarray:
    """``n/2`` disks of ``d0`` followed by ``n/2`` of ``d0/ratio``, shape ``(n,)``."""
    n = check_n_particles(n)
    return np.concatenate([np.full(n // 2, d0), np.full(n // 2, d0 / ratio)])


def box_side(diameters, phi) -> np.ndarray:
    """``L = sqrt(Σ π d²/4 / φ)``; diameters ``(..., N)``, phi ``(...)``."""
    area = np.sum(np.pi * np.asarray(diameters) ** 2 / 4.0, axis=-1)
    return np.sqrt(area / np.asarray(phi))


def packing_fraction(diameters, L) -> np.ndarray:
    """``φ = Σ π d_i²/4 / L²``."""
    return np.sum(np.pi * np.asarray(diameters) ** 2 / 4.0, axis=-1) / np.asarray(L) ** 2


class RelaxResult(NamedTuple):
    positions: np.ndarray  # (S, N, 2) real coordinates in [0, L)
    max_force: np.ndarray  # (S,)
    steps: np.ndarray  # (S,) minimiser steps used


def _fire_segment(r, diameters, L, pairs, ftol, steps, r_cut, skin, k):
    """FIRE on one sample until converged, rebuild needed, or ``steps`` done."""
    # Unwrapped within a segment: the rebuild test measures displacements since the
    # build, and a wrapped boundary crossing would look like a jump of L (a needless
    # rebuild that also restarts FIRE). The minimum image makes wrapping unnecessary.
    _, shift = jmd_space.periodic(L, wrapped=False)

    def force(x, **_):
        return E.forces(x / L, pairs, L, 0.0, k)

    def moved(x):
        return P.needs_rebuild(pairs, x / L, L, 0.0, r_cut, skin)

    state, n = fire_minimize(force, shift, r, ftol, steps, moved)
    return jnp.mod(state.position, L), jnp.max(jnp.abs(state.force)), n


_fire_batch = jax.jit(
    jax.vmap(_fire_segment, in_axes=(0, 0, 0, 0, None, None, None, None, None)),
    static_argnums=(5, 6, 7),
)


def relax(positions, diameters, L, *, ftol: float = 1e-13, max_steps: int = 200_000,
          k: float = 1.0, skin: float = 0.3, segment: int = 20_000,
          allow_float32: bool = False) -> RelaxResult:
    """Minimise the energy of a batch of packings at γ = 0 with FIRE.

    Args:
      positions: ``(S, N, 2)`` real coordinates; diameters ``(S, N)``; L ``(S,)``.
      ftol: stop when max |F| ≤ ftol [k d0].
    Returns:
      :class:`RelaxResult`; raises if ``max_steps`` is exhausted.
    """
    require_x64(allow_float32)
    r = jnp.asarray(positions)
    diam = jnp.asarray(diameters)
    L = jnp.asarray(L, r.dtype)
    r_cut = float(jnp.max(diam))
    r_list = r_cut + skin
    total = np.zeros(r.shape[0], np.int64)
    cap = P.suggest_capacity(P.count_candidates(r / L[:, None, None], L, 0.0, r_list))
    while True:
        pairs = P.build(r / L[:, None, None], diam, L, jnp.zeros_like(L), r_list, cap)
        if bool(jnp.any(pairs.overflow)):
            cap = P.suggest_capacity(pairs.count)
            continue
        r, fmax, n = _fire_batch(r, diam, L, pairs, ftol, segment, r_cut, skin, k)
        total += np.asarray(n)
        fm = np.asarray(fmax)
        if np.all(fm <= ftol):
            return RelaxResult(np.asarray(r), fm, total)
        if np.any(total > max_steps):
            raise RuntimeError(
                f"relaxation did not reach max|F| ≤ {ftol:g} within max_steps={max_steps}"
                f" (max|F| = {fm.max():.3g}); increase max_steps"
            )


def _compress_schedule(phi_start, phi, dphi_far, dphi, phi_near):
    out = []
    p = phi_start
    while p < phi - 1e-12:
        p = min(phi, p + (dphi_far if p < phi_near else dphi))
        out.append(p)
    return out


def compress(positions, diameters, L, phi, *, dphi=1e-3, dphi_far=5e-3, phi_near=0.83,
             ftol_step=1e-10, ftol=1e-13, k=1.0, progress=None):
    """Compress packings affinely to ``phi`` with relaxation after each step."""
    r = np.asarray(positions)
    L = np.asarray(L, np.float64)
    diam = np.asarray(diameters)
    phi_now = float(np.max(packing_fraction(diam, L)))
    sched = _compress_schedule(phi_now, phi, dphi_far, dphi, phi_near)
    for p in sched:
        L_new = box_side(diam, p)
        r = r * (L_new / L)[:, None, None]
        L = L_new
        last = p >= phi - 1e-12
        r = relax(r, diam, L, ftol=ftol if last else ftol_step, k=k).positions
        if progress is not None:
            progress(p)
    if not sched:
        r = relax(r, diam, L, ftol=ftol, k=k).positions
    return r, L


class PackingStats(NamedTuple):
    energy: np.ndarray  # (S,) [k d0²]
    pressure: np.ndarray  # (S,) [k]
    sigma: np.ndarray  # (S,) shear stress at γ = 0 [k]
    max_force: np.ndarray  # (S,) [k d0]
    z: np.ndarray  # (S,) contact number of non-rattlers
    n_rattlers: np.ndarray  # (S,)
    n_contacts: np.ndarray  # (S,) contacts between non-rattlers


def packing_stats(positions, diameters, L, k=1.0, skin=0.3) -> PackingStats:
    """Energy, pressure, σ, max |F|, z and rattlers of each packing at γ = 0."""
    r = jnp.asarray(positions)
    diam = jnp.asarray(diameters)
    L = jnp.asarray(L, r.dtype)
    s = r / L[:, None, None]
    r_list = float(jnp.max(diam)) + skin
    cap = P.suggest_capacity(P.count_candidates(s, L, 0.0, r_list))
    g = jnp.zeros_like(L)
    pl = P.build(s, diam, L, g, r_list, cap)
    n = r.shape[1]
    contact = E.contact_mask(s, pl, L, g)
    z, nr, nc = E.contact_number(contact, pl, n)
    return PackingStats(
        np.asarray(E.energy(s, pl, L, g, k)),
        np.asarray(E.pressure(s, pl, L, g, k)),
        np.asarray(E.shear_stress(s, pl, L, g, k)),
        np.asarray(jnp.max(jnp.abs(E.forces(s, pl, L, g, k)), axis=(-1, -2))),
        np.asarray(z), np.asarray(nr), np.asarray(nc),
    )


def random_positions(seed: int, samples: int, n: int, L) -> np.ndarray:
    """Uniform random positions ``(S, N, 2)`` in ``[0, L)²`` from ``seed``."""
    key = jax.random.PRNGKey(seed)
    u = jax.random.uniform(key, (samples, n, 2), dtype=jnp.float64)
    return np.asarray(u) * np.asarray(L)[:, None, None]


def estimate_phi_j(positions, diameters, L, *, dphi=2e-3, tol=1e-4, e_floor=1e-16,
                   k=1.0) -> np.ndarray:
    """φ_J per sample by decompression: step φ down by ``dphi`` (relaxing) until the
    energy per particle falls below ``e_floor``, then bisect the last bracket to
    ``tol``. Returns ``(S,)``."""
    out = []
    for r, d, Ls in zip(np.asarray(positions), np.asarray(diameters), np.asarray(L)):
        r, d, Ls = r[None], d[None], np.array([Ls])
        n = r.shape[1]

        def jammed(phi, r0, L0):
            L1 = box_side(d, phi)
            r1 = r0 * (L1 / L0)[:, None, None]
            r1 = relax(r1, d, L1, ftol=1e-13, k=k).positions
            e = packing_stats(r1, d, L1, k).energy[0] / n
            return e > e_floor, r1, L1

        hi = float(packing_fraction(d, Ls)[0])
        r_hi, L_hi = r, Ls
        lo = hi
        while True:
            lo = hi - dphi
            jam, r_lo, L_lo = jammed(lo, r_hi, L_hi)
            if not jam:
                break
            hi, r_hi, L_hi = lo, r_lo, L_lo
        while hi - lo > tol:
            mid = 0.5 * (hi + lo)
            jam, r_mid, L_mid = jammed(mid, r_hi, L_hi)
            if jam:
                hi, r_hi, L_hi = mid, r_mid, L_mid
            else:
                lo = mid
        out.append(0.5 * (hi + lo))
    return np.array(out)


def prepare(n: int, phi: float, samples: int = 1, seed: int = 0, *, phi_start: float = 0.80,
            dphi: float = 1e-3, ftol: float = 1e-13, k: float = 1.0,
            with_phi_j: bool = False, progress=None):
    """Prepare ``samples`` relaxed packings of ``n`` disks at packing fraction ``phi``.

    Deterministic in ``seed`` (all samples come from one key). Returns
    ``(Packings, PackingStats, phi_J or None)``.
    """
    require_x64()
    n = check_n_particles(n)
    phi = check_range("phi", phi, 0.0, 1.0, lo_open=True, hi_open=True)
    samples = check_range("samples", samples, 1, None, integer=True)
    seed = check_range("seed", seed, 0, 2**63 - 1, integer=True)
    phi_start = check_range("phi_start", phi_start, 0.0, 1.0, lo_open=True, hi_open=True)
    check_range("dphi", dphi, 0.0, 0.01, lo_open=True)
    check_range("ftol", ftol, 0.0, 1e-6, lo_open=True)
    if phi_start > phi:
        raise ParameterError(f"phi_start={phi_start} must not exceed phi={phi}")
    diam = np.broadcast_to(bidisperse_diameters(n), (samples, n)).copy()
    L0 = box_side(diam, phi_start)
    r = random_positions(seed, samples, n, L0)
    r, L = compress(r, diam, L0, phi, dphi=dphi, ftol=ftol, k=k, progress=progress)
    stats = packing_stats(r, diam, L, k)
    pk = Packings(np.asarray(r), diam, np.asarray(L), packing_fraction(diam, L))
    phi_j = estimate_phi_j(r, diam, L, k=k) if with_phi_j else None
    return pk, stats, phi_j
