"""jamshear.batching: the three ways a per-sample function runs over a batch give what
applying the function to each sample by hand gives (independent: a Python loop)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jamshear import batching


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
    np.testing.assert_allclose(np.asarray(got[0]).reshape(-1, 5), want0, rtol=1e-14)
    np.testing.assert_allclose(np.asarray(got[1]).reshape(-1), want1, rtol=1e-14)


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
    np.testing.assert_allclose(np.asarray(out), want, rtol=1e-14)


@pytest.mark.parametrize("keep_axis", [False, True])
def test_map_samples_shares_unbatched_leaves(keep_axis):
    """Leaves without a sample axis (a global counter) reach every sample unchanged and
    come back unmapped; batched leaves come back per sample."""
    B = 3
    s = jnp.arange(B * 2.0).reshape(B, 2)
    count = jnp.asarray(7)

    def fn(tree):
        x, k, w = tree
        if keep_axis:
            assert x.shape == (1, 2)
        else:
            assert x.shape == (2,)
        return (x * w + k, k + 1), jnp.sum(x)

    w = jnp.asarray([1.0, 2.0, 3.0])
    (x_out, k_out), extra = batching.map_samples(fn, (s, count, w), keep_axis)
    np.testing.assert_allclose(np.asarray(x_out), np.asarray(s * w[:, None] + 7))
    assert x_out.shape == (B, 2) and k_out.shape == () and int(k_out) == 8
    np.testing.assert_allclose(np.asarray(extra).reshape(-1), np.asarray(s.sum(-1)))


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
