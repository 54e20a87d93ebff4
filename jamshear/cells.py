"""Cell-list search for the half pair list in the sheared box: O(N) time and memory.

Cells live in *fractional* coordinates of ``B(γ) = L [[1, γ], [0, 1]]``, where the
periodic lattice is the unit square for every γ: a particle's cell is
``(⌊n_x s'_x⌋, ⌊n_y s'_y⌋)`` with ``s' = s − ⌊s⌋`` and cells wrap on the unit torus.

Cell size (why the tilt cannot hide a neighbour). A pair listed by the dense search has a
real separation ``Δr = B(γ) Δs`` with ``|Δr| < r_list`` for some ``Δs ≡ s_i − s_j`` (mod
ℤ², the image the Lees–Edwards minimum image picks). Inverting,
``Δs_y = Δy / L`` and ``Δs_x = (Δx − γ Δy) / L``, so by Cauchy–Schwarz

    |Δs_y| < r_list / L,        |Δs_x| ≤ |Δr| √(1 + γ²) / L < r_list √(1 + γ²) / L.

With ``n_y = ⌊L / r_list⌋`` and ``n_x = ⌊L / (r_list √(1 + γ²))⌋`` cells (each at least
as wide as those bounds, with a relative margin of 1e-9 for rounding) both members of a
listed pair sit in the same or adjacent cells (±1 in x and in y, on the torus): the
search of the 3 × 3 block around each particle's cell finds every pair, at any γ (at
|γ| = 1/2 the x cells are 1.118× wider than at γ = 0; the bound ``r (1 + |γ|)/L`` of the
sheared image shift would need 1.5×). The grid is chosen at run time from ``L`` and
``γ`` (no static shape depends on it); fewer than three cells along an axis
search the distinct offsets only (one cell: 0; two cells: 0, +1), so boxes only a few
``r_list`` wide are exact too, and the grid is capped at ``⌊√N⌋`` cells per side so that
the per-cell tables have a static size ``N``.

Each candidate is then accepted or rejected by *the dense build's own arithmetic*
(:func:`jamshear.pairs.pair_r2`, same operations on the same ``s``), so the two builds
give bit-identical pair sets; the list is sorted by ``(i, j)`` and padded with
``i = j = N − 1`` exactly like the dense one. There is no per-cell capacity: particles are
sorted by cell, and a ``while_loop`` runs over the rank ``k`` within a cell up to the
largest occupancy found at run time, so a dense cluster costs time, never a wrong list.
The only capacity is the list's own, ``P``; ``count`` is exact and ``overflow =
count > P`` as in the dense build (when it overflows, *which* pairs are kept differs from
the dense build's first-``P`` rows; the list is then discarded by every caller).

Work: ``5 N k_max`` candidate tests on grids of at least 3 × 3 cells (``k_max`` the
largest cell occupancy, ~10 at φ = 0.87), an argsort by cell and a sort of the ``P``
slots. Why not jax-md's
``partition.neighbor_list``: its fractional cell size (``_fractional_cell_size``) is right
for an upper-triangular box, but its grid is fixed at allocation on the host and a larger
strain raises ``CELL_SIZE_TOO_SMALL`` instead of coarsening; its cell capacity is a
second host-side re-allocation; it has one cutoff (no ``d_ij + skin``), an unsorted list,
and a ``dr_threshold`` update rule that knows nothing about the strain — all of which
this module must match, inside the jitted per-sample ``lax.cond`` of the time loops
(benchmarks/README.md, "Pair lists in O(N)", has the measured comparison).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jamshear.space import minimum_image_xy

Array = jnp.ndarray

_MARGIN = 1.0 + 1e-9  # relative head-room of a cell over the bound (rounding)


def pair_r2(s, L, gamma, a, b):
    """Squared Lees–Edwards separation ``|r_a − r_b|²`` of the index arrays ``a, b``;
    the operations of the dense search (``jamshear.pairs._candidates_one``) in the same
    order, so both searches accept the same pairs bit for bit."""
    dx, dy = minimum_image_xy(s[a, 0] - s[b, 0], s[a, 1] - s[b, 1], L, gamma)
    return dx * dx + dy * dy


def grid(L, gamma, r_list: float, n: int):
    """Cells per side ``(n_x, n_y)`` (int32 scalars) for list radius ``r_list``: the
    bound of the module docstring, at least 1, at most ``⌊√n⌋``."""
    cap = max(1, int(n ** 0.5))
    ny = jnp.floor(L / (r_list * _MARGIN))
    nx = jnp.floor(L / (r_list * _MARGIN * jnp.sqrt(1.0 + gamma * gamma)))
    clip = lambda m: jnp.clip(m, 1, cap).astype(jnp.int32)  # noqa: E731
    return clip(nx), clip(ny)


# cell offsets (dx, dy) searched from a particle's cell. Grids at least 3 x 3: the own
# cell (partners later in the cell order) and the four "forward" neighbours, one of each
# pair of opposite offsets, so each pair of particles is met once. Smaller grids: every
# distinct cell of the 3 x 3 block, partners later in the cell order.
_HALF = ((0, 0), (1, 0), (-1, 1), (0, 1), (1, 1))
_FULL = tuple((dx, dy) for dy in (-1, 0, 1) for dx in (-1, 0, 1))


def search(s, diameters, L, gamma, r_list: float, capacity: int, skin=None):
    """Half pair list of one sample by the cell search.

    Args:
      s: fractional positions ``(N, 2)`` (unwrapped); diameters ``(N,)``; L, gamma: ``()``.
      r_list: list radius (static); skin: if given (static), each pair within
        ``min(r_list, d_ij + skin)``.
      capacity: list slots ``P`` (static); 0 counts only.
    Returns:
      ``(i, j, count)``: int32 ``(P,)`` pairs sorted by ``(i, j)``, padding
      ``i = j = N − 1``; ``count`` () int32, the pairs found (may exceed ``P``).

    Steps (all O(N) memory): cell of every particle; particles sorted by cell (``order``;
    "sorted index" ``a`` below); for every particle and searched cell, the rank
    ``k < occupancy`` within the cell gives the candidate ``b = start + k``, tested with
    the dense build's arithmetic; accepted candidates are kept as bits of one 32-bit word
    per (particle, cell) — cells holding more than 32 particles take further passes —
    and laid out in the list by a gather (prefix sums over the bit counts, a binary
    search per slot), then sorted by ``(i, j)``.
    """
    n = s.shape[0]
    nx, ny = grid(L, gamma, r_list, n)
    w = s - jnp.floor(s)
    cx = jnp.clip(jnp.floor(w[:, 0] * nx).astype(jnp.int32), 0, nx - 1)
    cy = jnp.clip(jnp.floor(w[:, 1] * ny).astype(jnp.int32), 0, ny - 1)
    cell = cx + nx * cy  # < n_x n_y ≤ n
    order = jnp.argsort(cell).astype(jnp.int32)
    occ = jnp.zeros((n,), jnp.int32).at[cell].add(1)
    start = jnp.cumsum(occ) - occ
    k_max = jnp.max(occ)
    # sorted copies: candidates of neighbouring cells are close in memory
    xs, ys, cxs, cys = s[order, 0], s[order, 1], cx[order], cy[order]
    ds = jnp.asarray(diameters)[order]
    a = jnp.arange(n, dtype=jnp.int32)

    def offsets(table):
        ox = jnp.array([o[0] for o in table], jnp.int32)
        oy = jnp.array([o[1] for o in table], jnp.int32)
        if table is _HALF:
            ok = jnp.ones(len(table), bool)
        else:  # each distinct cell once: n = 1 -> offset 0; n = 2 -> offsets 0, +1
            okx = (ox == 0) | ((ox == 1) & (nx >= 2)) | ((ox == -1) & (nx >= 3))
            oky = (oy == 0) | ((oy == 1) & (ny >= 2)) | ((oy == -1) & (ny >= 3))
            ok = okx & oky
        nb = jnp.mod(cxs[:, None] + ox, nx) + nx * jnp.mod(cys[:, None] + oy, ny)
        own = (ox == 0) & (oy == 0) if table is _HALF else jnp.ones(len(table), bool)
        return start[nb], jnp.where(ok[None, :], occ[nb], 0), own

    def accept(b, has, own):
        r2 = pair_r2_sorted(xs, ys, L, gamma, a[:, None], b)
        if skin is None:
            rad2 = r_list * r_list
        else:
            rad = jnp.minimum(0.5 * (ds[a][:, None] + ds[b]) + skin, r_list)
            rad2 = rad * rad
        return has & (r2 < rad2) & (~own[None, :] | (b > a[:, None]))

    def run(table):
        nb_start, nb_occ, own = offsets(table)
        ncol = len(table)

        def word(base):
            """Bits of the accepted candidates of ranks base .. base + 31, (N, C)."""
            def body(k, bits):
                has = base + k < nb_occ
                b = jnp.where(has, nb_start + base + k, 0)
                keep = accept(b, has, own)
                return bits | (keep.astype(jnp.uint32) << k.astype(jnp.uint32))
            top = jnp.clip(k_max - base, 0, 32)
            return jax.lax.fori_loop(0, top, body, jnp.zeros((n, ncol), jnp.uint32))

        def lay_out(bits, base, total, li, lj):
            """Put the pairs of ``bits`` in list slots total, total + 1, ..."""
            pc = jax.lax.population_count(bits).astype(jnp.int32)  # (N, C)
            row_end = jnp.cumsum(jnp.sum(pc, axis=1, dtype=jnp.int32), dtype=jnp.int32)
            t = jnp.arange(capacity, dtype=jnp.int32) - total  # local rank of each slot
            valid = (t >= 0) & (t < row_end[-1])
            r = jnp.clip(t, 0, jnp.maximum(row_end[-1] - 1, 0))
            pa = jnp.searchsorted(row_end, r, side="right").astype(jnp.int32)
            pa = jnp.minimum(pa, n - 1)
            rr = r - (row_end[pa] - jnp.sum(pc[pa], axis=1, dtype=jnp.int32))
            col_end = jnp.cumsum(pc[pa], axis=1, dtype=jnp.int32)  # (P, C)
            c = jnp.minimum(jnp.sum(col_end <= rr[:, None], axis=1, dtype=jnp.int32), ncol - 1)
            rk = rr - (jnp.take_along_axis(col_end, c[:, None], 1)[:, 0] - pc[pa, c])
            wd = bits[pa, c]
            pos = jnp.zeros_like(rk)
            for step in (16, 8, 4, 2, 1):  # largest m with popcount(w mod 2^m) <= rk
                m = pos + step
                below = jax.lax.population_count(
                    wd & ((jnp.uint32(1) << m.astype(jnp.uint32)) - jnp.uint32(1)))
                pos = jnp.where(below.astype(jnp.int32) <= rk, m, pos)
            pb = nb_start[pa, c] + base + pos
            oi, oj = order[pa], order[jnp.clip(pb, 0, n - 1)]
            li = jnp.where(valid, jnp.minimum(oi, oj), li)
            lj = jnp.where(valid, jnp.maximum(oi, oj), lj)
            return li, lj

        fill = jnp.full((capacity,), n - 1, jnp.int32)

        def passes(carry):
            base, total, li, lj = carry
            bits = word(base)
            if capacity:
                li, lj = lay_out(bits, base, total, li, lj)
            found = jnp.sum(jax.lax.population_count(bits).astype(jnp.int32), dtype=jnp.int32)
            return base + 32, total + found, li, lj

        _, count, li, lj = jax.lax.while_loop(
            lambda c: c[0] < k_max, passes, (jnp.int32(0), jnp.int32(0), fill, fill))
        return li, lj, count

    small = (nx < 3) | (ny < 3)
    li, lj, count = jax.lax.cond(small, lambda: run(_FULL), lambda: run(_HALF))
    if not capacity:
        return li, lj, count
    if jax.config.jax_enable_x64:
        key = jnp.sort(li.astype(jnp.int64) * n + lj)
        return (key // n).astype(jnp.int32), (key % n).astype(jnp.int32), count
    li, lj = jax.lax.sort((li, lj), num_keys=2)
    return li, lj, count


def pair_r2_sorted(xs, ys, L, gamma, a, b):
    """:func:`pair_r2` on coordinate arrays ``xs, ys (N,)`` and index arrays ``a, b``.
    Symmetric bit for bit (``x − y = −(y − x)``, ``round`` is odd), so the order of the
    two particles does not matter."""
    dx, dy = minimum_image_xy(xs[a] - xs[b], ys[a] - ys[b], L, gamma)
    return dx * dx + dy * dy
