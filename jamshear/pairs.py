"""Half pair lists (each pair once, i < j) for a shearing box (docs/model.md §12).

A :class:`PairList` holds, per sample, a fixed number ``P`` of candidate pairs whose
Lees–Edwards separation was below the list radius when the list was built: one radius
``r_list`` for all pairs, or (``skin=`` given, what the time loops use) each pair's own
contact distance plus the skin, ``d_ij + skin`` — LAMMPS's per-type-pair cutoff + skin;
for the model's mixture (docs/model.md §1) at φ = 0.87 and skin 0.3 that lists 2907 instead of 3257 pairs of
N = 1000 (2241 in contact), and every slot costs the pair pass the same.
Padding slots have ``i = j = N − 1`` and ``mask = False``; pairs are sorted by the key
``i N + j`` so that per-pair data can follow a pair across rebuilds
(:func:`carry_over`).

Rebuild test (shear aware). Between builds a pair separation changes through the
non-affine motion of its particles *and* through the strain: at fixed fractional
coordinates ``Δx_ij = Δγ y_ij``. With ``u = max_i |L (s_i − s_i^build)|`` every pair that
is now closer than ``r_cut`` was closer than ``r_cut + skin`` at the build provided

    2 (1 + |γ|) u + |γ − γ_build| (r_cut + 2u) < skin,

(since ``|y_ij|`` changes only by the non-affine motion). :func:`needs_rebuild` evaluates
this bound. The same bound covers a per-pair list radius: a pair now in contact
(``r < d_ij ≤ r_cut``) was closer than ``d_ij + skin`` at the build, since its separation
changed by at most ``2 (1 + |γ|) u + |Δγ| (d_ij + 2u)``. A build that finds more pairs than the capacity sets the sticky ``overflow``
flag instead of dropping pairs silently; the runner then re-allocates and redoes the
chunk.

Two searches give the same list (same pairs, order, padding, ``dij``, ``count`` and
``overflow``; tests/test_cells.py): the dense O(N²) search over an ``(N, N)`` candidate
matrix with a row-wise compaction (:func:`_row_major_nonzero`), kept as the reference,
and the O(N) cell search of :mod:`jamshear.cells` (cells in fractional coordinates sized
so that the tilt cannot hide a neighbour; derivation there). ``method="auto"`` (every
call site's default) takes the dense search up to ``DENSE_MAX_N`` particles and the cells
above. Measured (benchmarks/README.md, "Pair lists in O(N)"): cells are faster from
N = 256 on (1.8 vs 8.1 ms; at N = 4000, 20 ms vs 2.4 s) and cost 8–24 force evaluations
per build up to N = 2.56·10⁵. Below N ≈ 10³ both take a few ms; ``DENSE_MAX_N = 512``
keeps the small systems of the tests and of the paper's N = 256 on the programs they
were validated with (a choice, not a measured optimum: the lists are identical). The batch is built one sample at a time (``lax.map``)
and the time loop rebuilds only the samples that need it. Sort keys ``i N + j`` need
int64 beyond N = 46 340 (:func:`pair_keys`; the runs enable x64).
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jamshear import batching, cells
from jamshear.space import minimum_image_xy


Array = jnp.ndarray

DENSE_MAX_N = 512  # "auto": dense search up to here, cells above (module docstring)


class PairList(NamedTuple):
    """Half pair list of a batch of samples (leading axes ``...``; one sample: none)."""

    i: Array  # (..., P) int32, first particle of the pair (i < j)
    j: Array  # (..., P) int32, second particle
    mask: Array  # (..., P) bool, True for real pairs
    dij: Array  # (..., P) float64, contact distance (d_i + d_j)/2 [d0]
    s_ref: Array  # (..., N, 2) fractional positions at the build
    gamma_ref: Array  # (...) strain at the build
    count: Array  # (...) int32, candidate pairs found at the last build
    overflow: Array  # (...) bool, sticky: some build found more than P pairs


def _candidates_one(s, L, gamma, r_list, diameters=None, skin=None):
    """(N, N) bool matrix of pairs i < j with ``|r_ij| < r_list``, or with
    ``|r_ij| < min(r_list, d_ij + skin)``, ``d_ij = (d_i + d_j)/2``, when ``skin`` is
    given (one sample)."""
    n = s.shape[0]
    # the minimum image on (N, N) components, not on an (N, N, 2) stack: same numbers,
    # 8-10x faster on CPU (N = 1000: 3.9 -> 0.4 ms) because nothing of size N² x 2 is
    # materialised
    sx, sy = s[:, 0], s[:, 1]
    dx, dy = minimum_image_xy(sx[:, None] - sx[None, :], sy[:, None] - sy[None, :], L, gamma)
    r2 = dx * dx + dy * dy
    upper = jnp.arange(n)[:, None] < jnp.arange(n)[None, :]
    if skin is None:
        return upper & (r2 < r_list * r_list)
    rad = jnp.minimum(0.5 * (diameters[:, None] + diameters[None, :]) + skin, r_list)
    return upper & (r2 < rad * rad)


def _row_major_nonzero(cand, capacity: int):
    """``jnp.nonzero(cand, size=capacity, fill_value=N - 1)`` of an ``(N, N)`` bool matrix,
    as int32 ``(i, j)`` in row-major order, ~3× faster on CPU at N = 1000 (4.4 vs 12.5 ms).

    ``jnp.nonzero`` runs a cumulative sum over all N² entries and scatters N² updates into
    the ``capacity`` slots. Here each row is compacted on its own (a row-wise cumsum gives
    the rank of every entry in its row; a binary search finds the column of the k-th
    candidate, k < W, giving an ``(N, W)`` table) and the table rows are laid end to end at
    offsets ``Σ_{i' < i} count_i'``: ``N W`` updates into the list instead of N². Row
    ``i`` holds its pairs ``i < j`` within the list radius, ~3 at the densities of
    interest, so ``W = max(32, 4 ⌈capacity/N⌉)`` rarely binds; if a row holds more than
    ``W`` the exact ``jnp.nonzero`` result is used instead (``lax.cond``), so the list is
    the same in every case (tests/test_pairs.py).
    """
    n = cand.shape[0]
    width = min(n, max(32, 4 * -(-capacity // n)))
    idx = jnp.arange(n, dtype=jnp.int32)
    rank = jnp.cumsum(cand, axis=1, dtype=jnp.int32)  # 1-based rank within the row
    per_row = rank[:, -1]

    def rows(_):
        k = jnp.arange(width, dtype=jnp.int32)
        # column of the (k+1)-th candidate of each row: the first c with rank[c] = k + 1
        # (rank is non-decreasing along a row: a binary search, not an N² scatter)
        table = jax.vmap(lambda rk: jnp.searchsorted(rk, k + 1, side="left"))(rank)
        table = table.astype(jnp.int32)
        start = jnp.cumsum(per_row) - per_row
        slot = jnp.where(k[None, :] < per_row[:, None], start[:, None] + k[None, :], capacity)
        fill = jnp.full((capacity,), n - 1, jnp.int32)
        i = fill.at[slot].set(jnp.broadcast_to(idx[:, None], (n, width)), mode="drop")
        return i, fill.at[slot].set(table, mode="drop")

    def generic(_):
        i, j = jnp.nonzero(cand, size=capacity, fill_value=n - 1)
        return i.astype(jnp.int32), j.astype(jnp.int32)

    return jax.lax.cond(jnp.max(per_row) > width, generic, rows, None)


def _build_one(s, diameters, L, gamma, r_list, capacity, skin=None, method="dense"):
    if method == "cells":
        i, j, count = cells.search(s, diameters, L, gamma, r_list, capacity, skin)
    else:
        cand = _candidates_one(s, L, gamma, r_list, diameters, skin)
        count = jnp.sum(cand, dtype=jnp.int32)
        i, j = _row_major_nonzero(cand, capacity)
    mask = jnp.arange(capacity) < count
    dij = 0.5 * (diameters[i] + diameters[j])
    return i, j, mask, dij, count


def resolve_method(method: str, n: int) -> str:
    """``"dense"`` or ``"cells"`` for ``method`` in ``{"auto", "dense", "cells"}``:
    ``"auto"`` takes the dense search up to ``DENSE_MAX_N`` particles (module
    docstring)."""
    if method == "auto":
        return "dense" if n <= DENSE_MAX_N else "cells"
    if method not in ("dense", "cells"):
        raise ValueError(f"method={method!r}: expected 'auto', 'dense' or 'cells'")
    return method


def build(s, diameters, L, gamma, r_list: float, capacity: int,
          skin: float | None = None, method: str = "auto") -> PairList:
    """Build the half pair list of ``s`` in the box ``B(γ)`` (jitted; see :func:`build_fn`).

    Args:
      s: fractional positions ``(..., N, 2)``.
      diameters: ``(..., N)``.
      L, gamma: ``(...)``.
      r_list: list radius ``r_cut + skin`` (static).
      capacity: pairs per sample (static).
      skin: if given (static), list each pair within ``min(r_list, d_ij + skin)``
        instead of within ``r_list`` (module docstring).
      method: ``"auto"`` (dense up to ``DENSE_MAX_N`` particles, cells above),
        ``"dense"`` or ``"cells"`` (static); every method gives the same list.
    """
    method = resolve_method(method, np.shape(s)[-2])  # concrete in the jit cache key
    return _build_jit(s, diameters, L, gamma, float(r_list), int(capacity),
                      None if skin is None else float(skin), method)


def build_fn(s, diameters, L, gamma, r_list: float, capacity: int,
             skin: float | None = None, method: str = "auto") -> PairList:
    """Traceable form of :func:`build` (use inside jitted code)."""
    s = jnp.asarray(s)
    batch = s.shape[:-2]
    n = s.shape[-2]
    method = resolve_method(method, n)
    L = jnp.broadcast_to(jnp.asarray(L, s.dtype), batch)
    gamma = jnp.broadcast_to(jnp.asarray(gamma, s.dtype), batch)
    diameters = jnp.broadcast_to(diameters, batch + (n,))

    def one(args):
        return _build_one(*args, r_list, capacity, skin, method)

    i, j, mask, dij, count = batching.map_over_batch(one, (s, diameters, L, gamma), batch)
    return PairList(i, j, mask, dij, s, gamma, count, count > capacity)


def count_candidates(s, L, gamma, r_list: float, diameters=None,
                     skin: float | None = None, method: str = "auto") -> np.ndarray:
    """Number of pairs :func:`build` would list, per sample (host helper for sizing);
    ``diameters (..., N)`` are needed with ``skin``. O(N) memory above ``DENSE_MAX_N``
    (``method`` as in :func:`build`)."""
    s = jnp.asarray(s)
    batch = s.shape[:-2]
    n = s.shape[-2]
    L = jnp.broadcast_to(jnp.asarray(L, s.dtype), batch)
    gamma = jnp.broadcast_to(jnp.asarray(gamma, s.dtype), batch)
    if skin is not None and diameters is None:
        raise ValueError("count_candidates: skin= needs the diameters")
    d = jnp.broadcast_to(jnp.asarray(1.0 if diameters is None else diameters, s.dtype),
                         batch + (n,))
    skin = None if skin is None else float(skin)
    method = resolve_method(method, n)
    f = lambda a, b, c, e: _count_one(a, b, c, e, float(r_list), skin, method)  # noqa: E731
    if not batch:
        return np.asarray(f(s, L, gamma, d))
    flat = zip(s.reshape((-1, n, 2)), L.reshape(-1), gamma.reshape(-1), d.reshape((-1, n)))
    return np.array([int(f(*a)) for a in flat]).reshape(batch)


_build_jit = jax.jit(build_fn, static_argnums=(4, 5, 6, 7))


@partial(jax.jit, static_argnums=(4, 5, 6))
def _count_one(s, L, gamma, diameters, r_list, skin, method):
    if method == "cells":
        return cells.search(s, diameters, L, gamma, r_list, 0, skin)[2]
    return jnp.sum(_candidates_one(s, L, gamma, r_list, diameters, skin))


def suggest_capacity(count, factor: float = 1.3, quantum: int = 256) -> int:
    """Capacity with head-room for ``count`` candidate pairs, rounded up to a multiple
    of ``quantum`` so that small changes in the count do not trigger recompilation."""
    need = factor * float(np.max(count)) + 1
    return int(quantum * max(1, np.ceil(need / quantum)))


def max_nonaffine_displacement(s, s_ref, L) -> Array:
    """``max_i |L (s_i − s_i^ref)|`` per sample, shape ``(...)``."""
    du = s - s_ref
    return jnp.asarray(L) * jnp.sqrt(jnp.max(jnp.sum(du * du, axis=-1), axis=-1))


def rebuild_drift(pairs: PairList, s, L, gamma, r_cut) -> Array:
    """The left side of the shear-aware rebuild bound (module docstring),
    ``2 (1 + |γ|) u + |γ − γ_build| (r_cut + 2u)`` with ``u = max_i |L (s_i − s_i^build)|``,
    per sample ``(...)`` [d0]: the list is valid while it stays below the skin."""
    u = max_nonaffine_displacement(s, pairs.s_ref, L)
    return 2.0 * (1.0 + jnp.abs(gamma)) * u + jnp.abs(gamma - pairs.gamma_ref) * (
        r_cut + 2.0 * u
    )


def needs_rebuild(pairs: PairList, s, L, gamma, r_cut: float, skin: float) -> Array:
    """Shear-aware rebuild test (module docstring), one bool per sample ``(...)``:
    :func:`rebuild_drift` ``≥ skin``."""
    return rebuild_drift(pairs, s, L, gamma, r_cut) >= skin


def pair_keys(pairs: PairList, n: int) -> Array:
    """Sort keys ``i N + j`` (padding has the largest key), shape ``(..., P)``; int64
    (int32 keys overflow beyond N = 46 340, where ``N² > 2³¹``)."""
    if not jax.config.jax_enable_x64 and n * n > np.iinfo(np.int32).max:
        raise ValueError(f"pair_keys: N = {n} needs int64 keys; enable jax_enable_x64")
    dtype = jnp.int64 if jax.config.jax_enable_x64 else jnp.int32
    return pairs.i.astype(dtype) * n + pairs.j.astype(dtype)


def carry_over(old: PairList, new: PairList, values, n: int, fill=0):
    """Move per-pair ``values`` ``(..., P_old)`` from ``old`` slots to ``new`` slots.

    Pairs present in both lists keep their value; new pairs get ``fill``.
    """
    k_old = pair_keys(old, n)
    k_new = pair_keys(new, n)

    def one(ko, kn, mo, v):
        pos = jnp.clip(jnp.searchsorted(ko, kn), 0, ko.shape[-1] - 1)
        hit = (ko[pos] == kn) & mo[pos]
        return jnp.where(hit, v[pos], jnp.asarray(fill, v.dtype))

    fn = one
    for _ in range(k_new.ndim - 1):
        fn = jax.vmap(fn)
    out = fn(k_old, k_new, old.mask, values)
    return jnp.where(new.mask, out, jnp.asarray(fill, out.dtype))
