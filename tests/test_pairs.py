"""Half pair lists in a shearing box (docs/model.md §12): completeness, overflow, shear-aware
rebuild test, carry-over of per-pair data. Reference: brute force over periodic images.
The list tests run for both searches, dense and cells (tests/test_cells.py compares the
two in depth)."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jamshear import pairs as P

R_CUT = 1.0
SKIN = 0.3


def config(n=64, phi=0.85, seed=0, unwrap=True):
    rng = np.random.default_rng(seed)
    d = np.where(np.arange(n) < n // 2, 1.0, 1 / 1.4)
    L = float(np.sqrt(np.sum(np.pi * d**2 / 4) / phi))
    s = rng.uniform(0, 1, (n, 2))
    if unwrap:
        s = s + rng.integers(-2, 3, (n, 2))
    return s, d, L


def brute_pairs(s, L, gamma, r):
    """Set of (i, j), i < j, with some periodic image closer than r (lattice search);
    ``r`` a number or an (N, N) matrix of per-pair radii."""
    s = np.asarray(s)
    B = L * np.array([[1.0, gamma], [0.0, 1.0]])
    offs = np.array(list(itertools.product(range(-2, 3), repeat=2)), float)
    ds = s[:, None, :] - s[None, :, :]
    ds = ds - np.round(ds)
    img = (ds[:, :, None, :] + offs) @ B.T  # (n, n, 25, 2)
    dmin = np.min(np.linalg.norm(img, axis=-1), axis=-1)
    i, j = np.nonzero(np.triu(dmin < r, k=1))
    return set(zip(i.tolist(), j.tolist()))


def listed(pl):
    m = np.asarray(pl.mask)
    return set(zip(np.asarray(pl.i)[m].tolist(), np.asarray(pl.j)[m].tolist()))


METHODS = ["dense", "cells"]


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("gamma", [0.0, 0.5, -0.37, 0.11])
def test_build_finds_exactly_the_brute_force_pairs(gamma, method):
    s, d, L = config(seed=1)
    r_list = R_CUT + SKIN
    pl = P.build(jnp.asarray(s), jnp.asarray(d), L, gamma, r_list, 1024, method=method)
    want = brute_pairs(s, L, gamma, r_list)
    assert listed(pl) == want
    assert int(pl.count) == len(want) and not bool(pl.overflow)
    # layout: sorted keys i N + j, i < j, padding (N−1, N−1) unmasked at the end
    n = len(s)
    m = np.asarray(pl.mask)
    i, j = np.asarray(pl.i), np.asarray(pl.j)
    assert np.all(i[m] < j[m])
    keys = i * n + j
    assert np.all(np.diff(keys[m]) > 0)
    assert np.all(~m[len(want):]) and np.all(i[~m] == n - 1) and np.all(j[~m] == n - 1)
    np.testing.assert_allclose(np.asarray(pl.dij)[m], 0.5 * (d[i[m]] + d[j[m]]))
    np.testing.assert_array_equal(pl.s_ref, s)
    assert float(pl.gamma_ref) == gamma


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("gamma", [0.0, -0.37])
def test_build_per_pair_radius(gamma, method):
    """``skin=``: pairs within d_ij + skin exactly (brute force), a strict subset of the
    uniform r_cut + skin list for a bidisperse mixture; count_candidates agrees."""
    s, d, L = config(n=96, seed=11, phi=0.86)
    dij = 0.5 * (d[:, None] + d[None, :])
    pl = P.build(jnp.asarray(s), jnp.asarray(d), L, gamma, R_CUT + SKIN, 2048, SKIN, method)
    want = brute_pairs(s, L, gamma, dij + SKIN)
    assert listed(pl) == want
    uniform = brute_pairs(s, L, gamma, R_CUT + SKIN)
    assert want < uniform and len(want) < 0.95 * len(uniform)
    assert int(P.count_candidates(jnp.asarray(s), L, gamma, R_CUT + SKIN, jnp.asarray(d),
                                  SKIN, method)) == len(want)
    m = np.asarray(pl.mask)
    np.testing.assert_array_equal(np.asarray(pl.dij)[m],
                                  dij[np.asarray(pl.i)[m], np.asarray(pl.j)[m]])
    with pytest.raises(ValueError, match="diameters"):
        P.count_candidates(jnp.asarray(s), L, gamma, R_CUT + SKIN, skin=SKIN)


@pytest.mark.parametrize("method", METHODS)
def test_build_batched_and_count_candidates(method):
    cfgs = [config(n=48, seed=s, phi=p) for s, p in [(2, 0.8), (3, 0.9)]]
    s = jnp.asarray(np.stack([c[0] for c in cfgs]))
    d = jnp.asarray(np.stack([c[1] for c in cfgs]))
    L = jnp.asarray([c[2] for c in cfgs])
    g = jnp.asarray([0.2, -0.4])
    pl = P.build(s, d, L, g, 1.3, 512, method=method)
    counts = P.count_candidates(s, L, g, 1.3, method=method)
    for b in range(2):
        want = brute_pairs(cfgs[b][0], cfgs[b][2], float(g[b]), 1.3)
        one = jax.tree.map(lambda a: a[b], pl)
        assert listed(one) == want
        assert int(counts[b]) == len(want) == int(pl.count[b])
    cap = P.suggest_capacity(counts)
    assert cap >= 1.3 * counts.max() and cap % 256 == 0


@pytest.mark.parametrize("gamma", [0.0, 0.37, -0.5])
def test_candidates_equal_minimum_image_distances(gamma):
    from jamshear.space import minimum_image

    s, d, L = config(n=80, seed=3)
    s = jnp.asarray(s)
    dr = minimum_image(s[:, None, :] - s[None, :, :], L, gamma)
    r2 = jnp.sum(dr * dr, axis=-1)
    want = np.triu(np.asarray(r2 < 1.3**2), k=1)
    np.testing.assert_array_equal(np.asarray(P._candidates_one(s, L, gamma, 1.3)), want)


@pytest.mark.parametrize("n,density,capacity", [
    (50, 0.1, 300),   # the row-wise path, padding at the end
    (50, 0.1, 40),    # more candidates than capacity: truncated like jnp.nonzero
    (200, 0.5, 12000),  # rows of ~100 > table width 60: the jnp.nonzero fallback
    (1, 0.0, 8),
])
def test_row_major_nonzero_equals_jnp_nonzero(n, density, capacity):
    rng = np.random.default_rng(n)
    cand = jnp.asarray(np.triu(rng.random((n, n)) < density, k=1))
    got = jax.jit(P._row_major_nonzero, static_argnums=1)(cand, capacity)
    want = jnp.nonzero(cand, size=capacity, fill_value=n - 1)
    for g, w in zip(got, want):
        assert g.dtype == jnp.int32
        np.testing.assert_array_equal(np.asarray(g), np.asarray(w))


@pytest.mark.parametrize("method", METHODS)
def test_overflow_flag_instead_of_silent_drop(method):
    s, d, L = config(seed=4)
    want = brute_pairs(s, L, 0.1, 1.3)
    cap = len(want) - 5
    pl = P.build(jnp.asarray(s), jnp.asarray(d), L, 0.1, 1.3, cap, method=method)
    assert bool(pl.overflow)
    assert int(pl.count) == len(want) > cap
    # batched: only the sample that does not fit is flagged
    s2, d2, L2 = config(seed=5, phi=0.5)
    n2 = len(brute_pairs(s2, L2, 0.1, 1.3))
    assert n2 < cap
    pl = P.build(jnp.asarray(np.stack([s, s2])), jnp.asarray(np.stack([d, d2])),
                 jnp.asarray([L, L2]), 0.1, 1.3, cap, method=method)
    np.testing.assert_array_equal(pl.overflow, [True, False])
    np.testing.assert_array_equal(pl.count, [len(want), n2])


def _trials(rng, s0, L, n_trials, u_max, dg_max):
    """Random non-affine moves (a few particles move far, the rest a little) and strains."""
    n = len(s0)
    u = rng.uniform(0, u_max, (n_trials, 1, 1))
    step = rng.normal(size=(n_trials, n, 2))
    step *= rng.uniform(0, 1, (n_trials, n, 1)) ** 4  # heavy tail: a few movers
    step /= np.max(np.linalg.norm(step, axis=-1), axis=-1)[:, None, None]
    s1 = s0 + u * step / L
    g0 = rng.uniform(-0.5, 0.5, n_trials)
    g1 = np.clip(g0 + rng.uniform(-dg_max, dg_max, n_trials), -0.5, 0.5)
    return s1, g0, g1


@pytest.mark.parametrize("per_pair", [False, True])
def test_needs_rebuild_is_conservative(per_pair):
    """Whenever needs_rebuild says "safe", every pair within r_cut now was in the list;
    with the per-pair list radius d_ij + skin, every pair in contact (r < d_ij) now."""
    rng = np.random.default_rng(6)
    s0, d, L = config(n=48, seed=6, phi=0.86)
    n_trials = 300
    s1, g0, g1 = _trials(rng, s0, L, n_trials, u_max=0.25, dg_max=0.5)
    r_list = R_CUT + SKIN
    pl = P.build(jnp.asarray(np.broadcast_to(s0, s1.shape)), jnp.asarray(d), jnp.full(n_trials, L),
                 jnp.asarray(g0), r_list, 1024, SKIN if per_pair else None)
    rebuild = np.asarray(P.needs_rebuild(pl, jnp.asarray(s1), L, jnp.asarray(g1), R_CUT, SKIN))
    safe = np.flatnonzero(~rebuild)
    assert 30 < len(safe) < n_trials - 30  # both outcomes well sampled
    reach = 0.5 * (d[:, None] + d[None, :]) if per_pair else R_CUT
    missed_unsafe = 0
    for t in range(n_trials):
        have = listed(jax.tree.map(lambda a: a[t], pl))
        missing = brute_pairs(s1[t], L, g1[t], reach) - have
        if not rebuild[t]:
            assert not missing, f"trial {t}: pairs {missing} entered r_cut unnoticed"
        missed_unsafe += bool(missing)
    assert missed_unsafe > 0  # the trials do bring new pairs in: the test has teeth


def test_needs_rebuild_triggers_on_pure_strain():
    """At fixed s a strain change alone moves pairs by Δγ y_ij: the test must see it, and
    a displacement-only criterion would miss pairs here."""
    rng = np.random.default_rng(7)
    skin = 0.1  # thin skin: a strain |Δγ| ≤ 1/2 can bring outside pairs into r_cut
    s0, d, L = config(n=64, seed=7, phi=0.86)
    pl0 = P.build(jnp.asarray(s0), jnp.asarray(d), L, 0.0, R_CUT + skin, 1024)
    have = listed(pl0)
    s = jnp.asarray(s0)
    # the bound at u = 0 is |Δγ| r_cut < skin
    assert not bool(P.needs_rebuild(pl0, s, L, 0.99 * skin / R_CUT, R_CUT, skin))
    assert bool(P.needs_rebuild(pl0, s, L, -1.01 * skin / R_CUT, R_CUT, skin))
    entered = 0
    for dg in rng.uniform(skin / R_CUT, 0.5, 20) * rng.choice([-1, 1], 20):
        assert bool(P.needs_rebuild(pl0, s, L, dg, R_CUT, skin))
        entered += bool(brute_pairs(s0, L, dg, R_CUT) - have)
    assert entered > 0
    assert float(P.max_nonaffine_displacement(s, pl0.s_ref, L)) == 0.0


def test_needs_rebuild_on_displacement():
    s0, d, L = config(seed=8)
    pl = P.build(jnp.asarray(s0), jnp.asarray(d), L, 0.0, R_CUT + SKIN, 1024)
    s1 = s0.copy()
    s1[3, 0] += 0.99 * SKIN / 2 / L  # 2u < skin at γ = 0
    assert not bool(P.needs_rebuild(pl, jnp.asarray(s1), L, 0.0, R_CUT, SKIN))
    s1[3, 0] += 0.02 * SKIN / 2 / L
    assert bool(P.needs_rebuild(pl, jnp.asarray(s1), L, 0.0, R_CUT, SKIN))
    np.testing.assert_allclose(P.max_nonaffine_displacement(jnp.asarray(s1), pl.s_ref, L),
                               1.01 * SKIN / 2, rtol=1e-10)


def test_carry_over_keeps_values_of_common_pairs():
    rng = np.random.default_rng(9)
    s0, d, L = config(seed=9)
    old = P.build(jnp.asarray(s0), jnp.asarray(d), L, 0.0, 1.3, 1024)
    s1 = s0 + rng.normal(scale=0.4 / L, size=s0.shape)
    new = P.build(jnp.asarray(s1), jnp.asarray(d), L, 0.2, 1.3, 1024)
    vals = jnp.asarray(rng.uniform(1, 2, old.i.shape))
    got = np.asarray(P.carry_over(old, new, vals, len(s0), fill=-1.0))
    table = {(a, b): v for a, b, v, m in zip(np.asarray(old.i), np.asarray(old.j),
                                               np.asarray(vals), np.asarray(old.mask)) if m}
    common = fresh = 0
    for slot, (a, b, m) in enumerate(zip(np.asarray(new.i), np.asarray(new.j),
                                         np.asarray(new.mask))):
        want = table.get((a, b), -1.0) if m else -1.0
        assert got[slot] == want
        common += want != -1.0
        fresh += m and want == -1.0
    assert common > 50 and fresh > 5  # both kinds of pairs present
    # batched (leading sample axis) equals per sample
    old2 = jax.tree.map(lambda a: jnp.stack([a, a]), old)
    new_b = jax.tree.map(lambda a, b: jnp.stack([a, b]), new, old)
    got_b = np.asarray(P.carry_over(old2, new_b, jnp.stack([vals, vals]), len(s0), fill=-1.0))
    np.testing.assert_array_equal(got_b[0], got)
    np.testing.assert_array_equal(got_b[1], np.where(np.asarray(old.mask), vals, -1.0))
