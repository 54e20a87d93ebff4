"""jamshear.batching: the three ways a per-sample function runs over a batch give what
applying the function to each sample by hand gives (independent: a Python loop)."""

import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jamshear import batching
from tolerances import EXACT_REL, FEW_OPS_REL


def _one(args):
    """A per-sample function with a scatter, two outputs of different shapes."""
    x, idx, c = args
    return jnp.zeros(5).at[idx].add(x * c), jnp.sum(x) + c


@pytest.mark.parametrize("batch", [(), (3,), (2, 3)])
def test_map_over_batch_equals_a_loop(batch):
    rng = np.random.default_rng(0)
    x = rng.normal(size=batch + (7,))
    idx = rng.integers(0, 5, size=batch + (7,))
    c = rng.normal(size=batch)
    got = batching.map_over_batch(_one, (jnp.asarray(x), jnp.asarray(idx), jnp.asarray(c)),
                                  batch)
    assert got[0].shape == batch + (5,) and got[1].shape == batch
    flat = [(x.reshape(-1, 7)[b], idx.reshape(-1, 7)[b], c.reshape(-1)[b])
            for b in range(int(np.prod(batch)))]
    want0 = np.array([np.bincount(i, weights=xx * cc, minlength=5) for xx, i, cc in flat])
    want1 = np.array([xx.sum() + cc for xx, _, cc in flat])
    np.testing.assert_allclose(np.asarray(got[0]).reshape(-1, 5), want0, rtol=FEW_OPS_REL)
    np.testing.assert_allclose(np.asarray(got[1]).reshape(-1), want1, rtol=FEW_OPS_REL)


def test_offset_indices_make_one_flat_system():
    """A flat scatter with offset indices equals per-sample scatters."""
    rng = np.random.default_rng(1)
    B, P, n = 4, 9, 6
    idx = rng.integers(0, n, size=(B, P))
    v = rng.normal(size=(B, P))
    flat = batching.offset_indices(jnp.asarray(idx), n)
    assert flat.shape == (B * P,)
    assert int(flat.min()) >= 0 and int(flat.max()) < B * n
    out = jnp.zeros(B * n).at[flat].add(jnp.asarray(v).reshape(-1)).reshape(B, n)
    want = np.array([np.bincount(idx[b], weights=v[b], minlength=n) for b in range(B)])
    np.testing.assert_allclose(np.asarray(out), want, rtol=FEW_OPS_REL)


@pytest.mark.parametrize("over", ["map_samples", "vmap_samples"])
@pytest.mark.parametrize("B", [1, 3])
def test_samples_share_unbatched_leaves(over, B):
    """Leaves without a sample axis (a global counter) reach every sample unchanged and
    come back unmapped; batched leaves come back per sample (one sample: no loop)."""
    s = jnp.arange(B * 2.0).reshape(B, 2)
    count = jnp.asarray(7)

    def fn(tree):
        x, k, w = tree
        assert x.shape == (2,) and k.shape == () and w.shape == ()
        return (x * w + k, k + 1), jnp.sum(x)

    w = jnp.arange(1.0, B + 1.0)
    (x_out, k_out), extra = getattr(batching, over)(fn, (s, count, w))
    np.testing.assert_allclose(np.asarray(x_out), np.asarray(s * w[:, None] + 7))
    assert x_out.shape == (B, 2) and k_out.shape == () and int(k_out) == 8
    assert extra.shape == (B,)
    np.testing.assert_allclose(np.asarray(extra), np.asarray(s.sum(-1)))


def _grow(ops):  # a per-sample branch: the true side is "expensive"
    x, c = ops
    return x * c + 1.0, c


def _keep(ops):
    return ops


@pytest.mark.parametrize("pred", [[True, False, True], [False, False, False]])
def test_cond_over_a_batch_equals_per_sample_conds(pred):
    """``batching.cond`` under vmap gives each sample its own branch (a Python loop of
    ``lax.cond`` is the reference), the operand's unbatched leaves broadcast."""
    x = jnp.asarray(np.random.default_rng(2).normal(size=(3, 4)))
    c = jnp.asarray(2.5)  # shared by the samples
    p = jnp.asarray(pred)
    got = jax.jit(jax.vmap(lambda p1, x1: batching.cond(p1, _grow, _keep, (x1, c)),
                           in_axes=(0, 0)))(p, x)
    for b in range(3):
        want = jax.lax.cond(p[b], _grow, _keep, (x[b], c))
        np.testing.assert_allclose(np.asarray(got[0][b]), np.asarray(want[0]), rtol=EXACT_REL)
    assert got[1].shape == (3,)
    # an unbatched predicate: one branch for the whole batch
    got = jax.vmap(lambda x1: batching.cond(p[0], _grow, _keep, (x1, c)))(x)
    np.testing.assert_allclose(np.asarray(got[0]),
                               np.asarray(x * c + 1.0 if pred[0] else x), rtol=EXACT_REL)


def test_cond_stays_a_branch_under_vmap():
    """Plain vmap of ``lax.cond`` with a per-sample predicate is a select that runs the
    true branch for every sample; ``batching.cond`` keeps a ``cond`` (gated by any) and
    maps the true branch over the samples (a rebuild costs ~150 steps)."""
    x = jnp.ones((3, 4))
    p = jnp.asarray([True, False, False])
    plain = jax.make_jaxpr(jax.vmap(lambda p1, x1: jax.lax.cond(p1, _grow, _keep,
                                                                (x1, 2.0))))(p, x)
    ours = jax.make_jaxpr(jax.vmap(lambda p1, x1: batching.cond(p1, _grow, _keep,
                                                                (x1, jnp.asarray(2.0)))))(p, x)
    assert "cond[" not in str(plain) and "select_n" in str(plain)
    assert "cond[" in str(ours) and "scan[" in str(ours)


def _scatter_one(x, idx, c):
    return jnp.zeros(5).at[idx].add(x * c), jnp.sum(x) + c


def _scatter_flat(x, idx, c):
    nb = x.shape[0]
    flat = batching.offset_indices(idx, 5)
    return (jnp.zeros(nb * 5).at[flat].add((x * c[:, None]).reshape(-1)).reshape(nb, 5),
            jnp.sum(x, -1) + c)


@pytest.mark.parametrize("mode", ["map", "flat"])
@pytest.mark.parametrize("B", [1, 4])
def test_per_sample_rule_equals_a_loop_in_both_modes(mode, B):
    """``batching.per_sample`` under vmap (``lax.map`` or the flat implementation)
    equals the function applied to each sample by hand; without vmap it is the function
    itself (the same compiled program)."""
    rng = np.random.default_rng(3)
    x = jnp.asarray(rng.normal(size=(B, 7)))
    idx = jnp.asarray(rng.integers(0, 5, size=(B, 7)))
    c = jnp.asarray(1.5)  # unbatched: broadcast by the rule
    f = batching.per_sample(_scatter_one, _scatter_flat, mode=mode)
    got = jax.jit(jax.vmap(f, in_axes=(0, 0, None)))(x, idx, c)
    for b in range(B):
        want = _scatter_one(x[b], idx[b], c)
        np.testing.assert_allclose(np.asarray(got[0][b]), np.asarray(want[0]), rtol=FEW_OPS_REL)
        np.testing.assert_allclose(float(got[1][b]), float(want[1]), rtol=FEW_OPS_REL)
    one = [jax.jit(g).lower(x[0], idx[0], c).as_text() for g in (f, _scatter_one)]
    strip = [re.sub(r"loc\([^)]*\)|#loc\d*|@jit_\w+", "", s) for s in one]
    assert strip[0] == strip[1]


@pytest.mark.parametrize("mode", ["map", "flat"])
def test_gradients_pass_through_both_rules(mode):
    """``jax.grad`` through ``per_sample`` and ``cond`` (a ``custom_vmap`` has no
    transpose; the rules carry a ``custom_jvp``) equals the gradient of the plain
    function and of ``lax.cond``, over a batch and on one sample."""
    rng = np.random.default_rng(4)
    x = jnp.asarray(rng.normal(size=(3, 7)))
    idx = jnp.asarray(rng.integers(0, 5, size=(3, 7)))
    p = jnp.asarray([True, False, True])
    c = jnp.asarray(1.5)
    f = batching.per_sample(_scatter_one, _scatter_flat, mode=mode)

    def loss(scatter, branch):
        def one(p1, x1, i1):
            y, s = scatter(x1, i1, c)
            z, _ = branch(p1, _grow, _keep, (y, c))
            return jnp.sum(z**2) + s**2
        return lambda x: jnp.sum(jax.vmap(one)(p, x, idx))

    got = jax.jit(jax.grad(loss(f, batching.cond)))(x)
    want = jax.grad(loss(_scatter_one, jax.lax.cond))(x)
    np.testing.assert_allclose(np.asarray(got), np.asarray(want), rtol=FEW_OPS_REL)
    one = jax.grad(lambda x1: jnp.sum(batching.cond(p[0], _grow, _keep,
                                                    (f(x1, idx[0], c)[0], c))[0] ** 2))(x[0])
    ref = jax.grad(lambda x1: jnp.sum(jax.lax.cond(p[0], _grow, _keep,
                                                   (_scatter_one(x1, idx[0], c)[0], c))[0] ** 2))(x[0])
    np.testing.assert_allclose(np.asarray(one), np.asarray(ref), rtol=FEW_OPS_REL)


def test_modes_are_checked_and_default_by_platform():
    assert batching.default_mode("cpu") == "map"
    assert batching.default_mode("gpu") == "flat"
    assert batching.check_mode(None, "cpu") == "map"
    with pytest.raises(ValueError, match="batch_mode='vmap' is not one of"):
        batching.check_mode("vmap")


def test_jitted_map_over_batch_matches_eager():
    x = jnp.linspace(0, 1, 12).reshape(3, 4)
    f = jax.jit(lambda a: batching.map_over_batch(lambda r: jnp.cumsum(r), a, (3,)))
    np.testing.assert_allclose(np.asarray(f(x)), np.cumsum(np.asarray(x), axis=-1))
