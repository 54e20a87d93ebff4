"""The cell-list search (jamshear/cells.py) gives the dense search's PairList exactly.

References: the dense O(N²) search (jamshear.pairs, method="dense") field by field, and
for one configuration an independent plain-numpy brute force over lattice images written
here (real coordinates, nearest of the 3 x 3 images, no jamshear code)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jamshear import cells, packing
from jamshear import pairs as P

SKIN = 0.3
GAMMAS = [-0.5, -0.31, 0.0, 0.17, 0.5]


def random_config(n, seed, phi=0.87, unwrap=True):
    rng = np.random.default_rng(seed)
    d = np.asarray(packing.bidisperse_diameters(n))
    L = float(packing.box_side(d, phi))
    s = rng.uniform(0, 1, (n, 2))
    if unwrap:  # the time loops never wrap s
        s = s + rng.integers(-3, 4, (n, 2))
    return s, d, L


R_LIST = 1.0 + SKIN  # bidisperse_diameters: d ∈ {1/1.4, 1}


def both(s, d, L, gamma, skin=SKIN, capacity=None):
    """Dense and cell lists (``capacity``: 8 N rounded, one compilation per N)."""
    r_list = float(np.max(d)) + SKIN
    s, d = jnp.asarray(s), jnp.asarray(d)
    if capacity is None:
        capacity = P.suggest_capacity(8 * s.shape[0])
    dense = P.build(s, d, L, gamma, r_list, capacity, skin, method="dense")
    cell = P.build(s, d, L, gamma, r_list, capacity, skin, method="cells")
    return dense, cell, r_list


def assert_same(a, b, fields=P.PairList._fields):
    for f in fields:
        np.testing.assert_array_equal(np.asarray(getattr(a, f)), np.asarray(getattr(b, f)),
                                      err_msg=f)


@pytest.mark.parametrize("gamma", GAMMAS)
@pytest.mark.parametrize("n", [16, 64, 300])
def test_random_configurations_same_list_as_dense(n, gamma):
    """Both species (per-pair radius d_ij + skin, or one radius), |γ| up to 1/2 exactly,
    boxes from 3 cells wide (N = 16: L ≈ 3.8, r_list = 1.3) to ~10."""
    s, d, L = random_config(n, seed=1000 * n + int(100 * gamma) + 100)
    for skin in (SKIN, None):
        dense, cell, _ = both(s, d, L, gamma, skin)
        assert_same(dense, cell)
        assert int(cell.count) > 0 and not bool(cell.overflow)
        m = np.asarray(cell.mask)
        # all three species pairs (small-small, small-large, large-large) are listed
        assert len(set(np.round(np.asarray(cell.dij)[m], 12).tolist())) == 3


def test_small_boxes_use_every_distinct_cell_once():
    """n_x, n_y ∈ {1, 2, 3}: the searched cells must not repeat (a repeat would list a
    pair twice) nor miss one."""
    for n, L in [(6, 2.0), (12, 3.5), (30, 6.0)]:
        s = np.random.default_rng(n).uniform(0, 1, (n, 2))
        d = np.where(np.arange(n) % 2 == 0, 1.0, 1.4)
        for g in (-0.5, 0.0, 0.5):
            nx, ny = (int(x) for x in cells.grid(L, g, 1.4 + SKIN, n))
            assert 1 <= nx <= 3 and 1 <= ny <= 3
            dense, cell, _ = both(s, d, L, g)
            assert_same(dense, cell)


@pytest.mark.parametrize("gamma", [-0.5, 0.0, 0.5])
def test_relaxed_reference_packing(reference_packing, gamma):
    ref = reference_packing
    s = ref["positions"] / ref["L"]
    dense, cell, _ = both(s, ref["diameters"], ref["L"], gamma)
    assert_same(dense, cell)
    # a batch of two (lax.map path) and the count helper
    sb = np.stack([s, s + 0.25])
    db = np.stack([ref["diameters"]] * 2)
    Lb = jnp.full((2,), ref["L"])
    cap = int(dense.mask.shape[-1])
    a = P.build(sb, db, Lb, gamma, R_LIST, cap, SKIN, method="dense")
    b = P.build(sb, db, Lb, gamma, R_LIST, cap, SKIN, method="cells")
    assert_same(a, b)
    np.testing.assert_array_equal(
        P.count_candidates(sb, Lb, gamma, R_LIST, db, SKIN, method="cells"), a.count)


@pytest.mark.parametrize("gamma", [-0.5, 0.0, 0.25, 0.5])
def test_particles_exactly_on_cell_faces(gamma):
    """Positions on the grid lines ``k/n_x``, ``k/n_y`` (and at 0, 1 − ε, negative
    unwrapped copies): the floor of the cell index is at its edge."""
    n = 256
    d = np.asarray(packing.bidisperse_diameters(n))
    L = float(packing.box_side(d, 0.87))
    nx, ny = (int(x) for x in cells.grid(L, gamma, R_LIST, n))
    rng = np.random.default_rng(7)
    sx = rng.integers(0, nx, n) / nx
    sy = rng.integers(0, ny, n) / ny
    s = np.stack([sx, sy], -1)
    s[:20, 0] = np.nextafter(1.0, 0.0)  # 1 − ε: the last cell, next to cell 0
    s[20:40, 1] = -np.finfo(float).tiny  # wraps to 1.0 − 0: clipped into the last cell
    s[40:80] -= 1.0  # unwrapped copies
    s[80:120] += rng.uniform(-1e-9, 1e-9, (40, 2))  # just either side of a face
    dense, cell, _ = both(s, d, L, gamma)
    assert int(dense.count) > 0
    assert_same(dense, cell)


def test_more_than_32_particles_in_a_cell():
    """A cell holding > 32 particles takes a second 32-bit pass (no per-cell capacity)."""
    n = 400
    s, d, L = random_config(n, seed=3, unwrap=False)
    s[:90] = 0.5 + np.random.default_rng(4).uniform(0, 0.3 / L, (90, 2))  # one clump
    dense, cell, _ = both(s, d, L, 0.2, capacity=P.suggest_capacity(8 * n + 90 * 89 // 2))
    assert not bool(cell.overflow)
    w = np.mod(s, 1.0)
    nx, ny = (int(x) for x in cells.grid(L, 0.2, R_LIST, n))
    occ = np.bincount(np.floor(w[:, 0] * nx).astype(int) + nx * np.floor(w[:, 1] * ny).astype(int))
    assert occ.max() > 64  # three passes
    assert_same(dense, cell)


def test_overflow_detected_and_recovered():
    s, d, L = random_config(200, seed=9)
    dense, _, r_list = both(s, d, L, 0.4)
    want = int(dense.count)
    small = P.build(s, d, L, 0.4, r_list, want - 10, SKIN, method="cells")
    assert bool(small.overflow) and int(small.count) == want  # exact count
    ref = P.build(s, d, L, 0.4, r_list, want - 10, SKIN, method="dense")
    assert bool(ref.overflow) and int(ref.count) == want
    # the list kept in the slots is real pairs (which ones differs from dense)
    m = np.asarray(small.mask)
    assert m.all()
    big = P.build(s, d, L, 0.4, r_list, P.suggest_capacity(small.count), SKIN,
                  method="cells")
    assert not bool(big.overflow)
    assert_same(big, P.build(s, d, L, 0.4, r_list, P.suggest_capacity(small.count), SKIN,
                             method="dense"))
    got = set(zip(np.asarray(small.i).tolist(), np.asarray(small.j).tolist()))
    mb = np.asarray(big.mask)
    assert got <= set(zip(np.asarray(big.i)[mb].tolist(), np.asarray(big.j)[mb].tolist()))


def test_overflow_is_sticky_in_the_time_loop_rebuild(monkeypatch):
    """maybe_rebuild ORs the flag of the new list with the old one (cell search)."""
    from jamshear.dynamics import overdamped as OD

    monkeypatch.setattr(P, "DENSE_MAX_N", 0)
    jax.clear_caches()  # jitted callers of build_fn resolve "auto" when traced
    s, d, L = random_config(200, seed=2)
    assert P.resolve_method("auto", 200) == "cells"
    r_cut = float(d.max())
    count = int(P.count_candidates(s, L, 0.0, r_cut + SKIN, d, SKIN))
    lp_small = OD.ListParams(r_cut, SKIN, count - 1)
    system = OD.System(jnp.array([L]), jnp.asarray(d)[None], jnp.array([0.1]),
                       jnp.array([1.0]), jnp.array([1.0]))
    pl = lp_small.build(jnp.asarray(s)[None], system.diameters, system.L, jnp.zeros(1),
                        jit=True)
    assert bool(pl.overflow[0]) and int(pl.count[0]) == count
    # a list that fits, flagged by an earlier build; a move forces a rebuild that fits:
    # the flag stays set
    lp = OD.ListParams(r_cut, SKIN, P.suggest_capacity(count))
    fit = lp.build(jnp.asarray(s)[None], system.diameters, system.L, jnp.zeros(1), jit=True)
    assert not bool(fit.overflow[0])
    s2 = jnp.asarray(s)[None].at[0, 0, 0].add(1.0 / L)
    new, _, rebuilt = OD.maybe_rebuild(fit, s2, system, jnp.zeros(1), lp)
    assert bool(rebuilt) and not bool(new.overflow[0])
    new, _, rebuilt = OD.maybe_rebuild(fit._replace(overflow=jnp.array([True])), s2, system,
                                       jnp.zeros(1), lp)
    assert bool(rebuilt) and bool(new.overflow[0])
    jax.clear_caches()


def test_independent_numpy_brute_force():
    """Plain numpy: real coordinates r = B(γ) s, all 3 x 3 lattice images, nearest one;
    pairs closer than d_ij + skin. Pairs within 1e-9 of the threshold are left out of the
    comparison (rounding decides them)."""
    n, gamma = 500, 0.43
    s, d, L = random_config(n, seed=21)
    B = L * np.array([[1.0, gamma], [0.0, 1.0]])
    r = np.mod(s, 1.0) @ B.T
    best = np.full((n, n), np.inf)
    for a in (-1, 0, 1):
        for b in (-1, 0, 1):
            shift = np.array([a, b], float) @ B.T
            diff = r[:, None, :] - r[None, :, :] + shift
            best = np.minimum(best, np.sqrt(np.einsum("ijk,ijk->ij", diff, diff)))
    rad = 0.5 * (d[:, None] + d[None, :]) + SKIN
    iu = np.triu_indices(n, 1)
    close = best[iu] < rad[iu]
    near = np.abs(best[iu] - rad[iu]) < 1e-9
    want = set(zip(iu[0][close & ~near].tolist(), iu[1][close & ~near].tolist()))
    unsure = set(zip(iu[0][near].tolist(), iu[1][near].tolist()))
    cap = P.suggest_capacity(len(want) + len(unsure))
    pl = P.build(s, d, L, gamma, R_LIST, cap, SKIN, method="cells")
    m = np.asarray(pl.mask)
    got = set(zip(np.asarray(pl.i)[m].tolist(), np.asarray(pl.j)[m].tolist()))
    assert got - unsure == want
    assert len(want) > 2 * n  # a real test: ~3 pairs per particle


def test_auto_method_by_size():
    assert P.resolve_method("auto", P.DENSE_MAX_N) == "dense"
    assert P.resolve_method("auto", P.DENSE_MAX_N + 1) == "cells"
    with pytest.raises(ValueError, match="method"):
        P.resolve_method("grid", 10)


def test_pair_keys_need_int64_beyond_46340():
    pl = P.PairList(*(jnp.zeros(1, jnp.int32) for _ in range(2)), jnp.zeros(1, bool),
                    jnp.zeros(1), jnp.zeros((1, 2)), jnp.zeros(()), jnp.zeros((), jnp.int32),
                    jnp.zeros((), bool))
    pl = pl._replace(i=jnp.array([50_000], jnp.int32), j=jnp.array([99_999], jnp.int32))
    k = P.pair_keys(pl, 100_000)
    assert k.dtype == jnp.int64 and int(k[0]) == 50_000 * 100_000 + 99_999


def test_run_identical_with_dense_and_cell_lists(reference_packing, monkeypatch):
    """A short jamshear.run (1 cycle at ω = 1, γ0 = 0.4: the strain swing alone,
    |Δγ| r_cut > skin, forces rebuilds inside the loop): the time loop builds through
    ListParams.build -> pairs.build_fn(method="auto"), so DENSE_MAX_N picks the search;
    both runs give the same numbers."""
    from jamshear import oscillatory as R
    from jamshear.io import Packings

    ref = reference_packing
    pk = Packings(ref["positions"][None], ref["diameters"][None], np.array([ref["L"]]),
                  np.array([0.87]))
    # Euler: 126 steps a cycle at ω = 1 (RKC takes ≥ 2000), and the list builds are
    # what is compared
    cfg = R.make_config(0.4, 1.0, samples=1, cycles=1, record_cycles=1, integrator="euler")
    out = {}
    for threshold in (10**9, 0):  # dense everywhere, then cells everywhere
        monkeypatch.setattr(P, "DENSE_MAX_N", threshold)
        jax.clear_caches()  # the jitted chunk must be traced again with the new choice
        out[threshold] = R.run(pk, cfg, progress=False, check_dt=False).data
    jax.clear_caches()
    a, b = out[10**9], out[0]
    assert a.keys() == b.keys()
    compared = 0
    for k in a:
        x, y = np.asarray(a[k]), np.asarray(b[k])
        if x.dtype.kind in "fiub":
            np.testing.assert_array_equal(x, y, err_msg=k)
            compared += 1
    assert compared > 3
