"""Sheared box and Lees–Edwards minimum image (docs/model.md §2) against brute force and jax-md."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from jax_md import space as jmd_space

from jamshear import space
from tolerances import EXACT_REL, POSITION_ABS, ROUNDOFF_ABS

ROUNDOFF = 1e-12  # relative, coordinate transforms of O(1)-O(L) numbers in float64


def brute_force_images(ds, L, gamma, reach=2):
    """All periodic images of fractional separations ``ds (M, 2)`` in ``B(γ)``.

    Returns ``(M, K, 2)`` real separations ``B(γ)(ds_reduced + n)`` for every integer
    ``n`` with ``|n_x|, |n_y| ≤ reach`` (after reducing ``ds`` to ``[−½, ½)²``), built
    from the lattice vectors alone (no Lees–Edwards logic).
    """
    ds = np.asarray(ds, np.float64)
    ds = ds - np.round(ds)
    offs = np.array(list(itertools.product(range(-reach, reach + 1), repeat=2)), float)
    img = ds[:, None, :] + offs[None, :, :]
    B = np.array([[1.0, gamma], [0.0, 1.0]]) * L
    return img @ B.T


def nearest_image(ds, L, gamma):
    """Brute-force nearest image and the gap to the second nearest, ``(M, 2), (M,)``."""
    img = brute_force_images(ds, L, gamma)
    d = np.linalg.norm(img, axis=-1)
    order = np.argsort(d, axis=-1)
    m = np.arange(len(ds))
    return img[m, order[:, 0]], d[m, order[:, 1]] - d[m, order[:, 0]]


def is_lattice_vector(dr, ds, L, gamma, tol=1e-9):
    """``dr − B ds`` is ``B n`` with integer ``n``."""
    n = np.asarray(space.to_fractional(jnp.asarray(dr) - space.to_real(ds, L, gamma), L, gamma))
    return np.all(np.abs(n - np.round(n)) < tol)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_minimum_image_matches_brute_force(seed):
    rng = np.random.default_rng(seed)
    L = rng.uniform(5.0, 40.0)
    for gamma in np.concatenate([[-0.5, 0.5, 0.0], rng.uniform(-0.5, 0.5, 7)]):
        # unwrapped separations: fractional coordinates are never wrapped in jamshear
        ds = rng.uniform(-0.5, 0.5, (4000, 2)) + rng.integers(-3, 4, (4000, 2))
        got = np.asarray(space.minimum_image(jnp.asarray(ds), L, gamma))
        want, gap = nearest_image(ds, L, gamma)
        # LE picks the nearest image whenever that is closer than L/2 (one row with
        # |dy| < L/2, one image in it with |dx| < L/2); demand a unique nearest image.
        ok = (np.linalg.norm(want, axis=-1) < 0.5 * L * (1 - 1e-9)) & (gap > 1e-9 * L)
        assert ok.mean() > 0.5
        np.testing.assert_allclose(got[ok], want[ok], rtol=0, atol=ROUNDOFF * L)
        # every result is an image of the pair and lies in the LE cell |dx|, |dy| ≤ L/2
        assert is_lattice_vector(got, ds, L, gamma)
        assert np.all(np.abs(got) <= 0.5 * L * (1 + 1e-12))
        # and is never shorter than the true nearest image
        assert np.all(np.linalg.norm(got, axis=-1) >= np.linalg.norm(want, axis=-1) - 1e-9)


def test_minimum_image_matches_jax_md_for_contact_range_pairs():
    rng = np.random.default_rng(3)
    L = 13.2
    for gamma in [-0.5, -0.31, 0.0, 0.17, 0.5]:
        box = space.sheared_box(L, gamma)
        disp, _ = jmd_space.periodic_general(box, fractional_coordinates=True, wrapped=False)
        # pairs at real distance < 2 d0 placed anywhere, including across the y boundary
        s_j = rng.uniform(0, 1, (3000, 2))
        dr = rng.uniform(-1.4, 1.4, (3000, 2))
        s_i = s_j + np.asarray(space.to_fractional(jnp.asarray(dr), L, gamma))
        s_i = np.mod(s_i, 1.0) + rng.integers(-2, 3, s_i.shape)
        ours = np.asarray(space.minimum_image(jnp.asarray(s_i - s_j), L, gamma))
        theirs = np.asarray(jax.vmap(disp)(jnp.asarray(s_i), jnp.asarray(s_j)))
        np.testing.assert_allclose(ours, dr, atol=POSITION_ABS)
        np.testing.assert_allclose(ours, theirs, atol=POSITION_ABS)


def test_minimum_image_broadcasts_over_samples():
    rng = np.random.default_rng(4)
    ds = rng.uniform(-2, 2, (3, 50, 2))
    L = np.array([8.0, 11.0, 20.0])
    g = np.array([-0.4, 0.1, 0.5])
    batched = np.asarray(space.minimum_image(jnp.asarray(ds), L[:, None], g[:, None]))
    for b in range(3):
        one = np.asarray(space.minimum_image(jnp.asarray(ds[b]), L[b], g[b]))
        np.testing.assert_array_equal(batched[b], one)


def test_sheared_box_and_transforms():
    L, g = 7.5, 0.23
    np.testing.assert_allclose(space.sheared_box(L, g), L * np.array([[1, g], [0, 1]]))
    box = np.asarray(space.sheared_box(np.array([2.0, 3.0]), np.array([0.1, -0.2])))
    assert box.shape == (2, 2, 2)
    np.testing.assert_allclose(box[1], 3.0 * np.array([[1, -0.2], [0, 1]]))
    rng = np.random.default_rng(5)
    s = rng.uniform(-1, 2, (40, 2))
    r = np.asarray(space.to_real(jnp.asarray(s), L, g))
    np.testing.assert_allclose(r, s @ np.asarray(space.sheared_box(L, g)).T, rtol=ROUNDOFF)
    np.testing.assert_allclose(space.to_fractional(r, L, g), s, rtol=0, atol=ROUNDOFF * 10)
    # non-affine position r̃ = r − γ y e_x = L s (Eq. 7)
    rt = np.asarray(space.to_nonaffine(jnp.asarray(s), L))
    np.testing.assert_allclose(rt, r - g * r[:, 1:2] * np.array([1.0, 0.0]), atol=ROUNDOFF_ABS)
    w = np.asarray(space.wrap_real(jnp.asarray(r), L))
    assert np.all((w >= 0) & (w < L))
    assert np.all(np.abs((w - r) / L - np.round((w - r) / L)) < 1e-12)


def test_transforms_batched_per_sample():
    rng = np.random.default_rng(6)
    s = rng.uniform(0, 1, (3, 10, 2))
    L = np.array([5.0, 6.0, 7.0])
    g = np.array([0.1, -0.3, 0.5])
    r = np.asarray(space.to_real(jnp.asarray(s), L, g))
    for b in range(3):
        np.testing.assert_allclose(r[b], space.to_real(jnp.asarray(s[b]), L[b], g[b]))
    np.testing.assert_allclose(space.to_fractional(r, L, g), s, atol=1e-14)
    np.testing.assert_allclose(space.to_nonaffine(jnp.asarray(s), L), s * L[:, None, None])


@pytest.mark.parametrize("gamma", [0.7, -0.62, 1.5, 2.49, -3.2])
def test_remap_keeps_particles_and_images(gamma):
    rng = np.random.default_rng(7)
    L = 9.0
    s = jnp.asarray(rng.uniform(0, 1, (64, 2)))
    s2, g2 = space.remap(s, jnp.asarray(gamma))
    assert -0.5 <= float(g2) <= 0.5
    np.testing.assert_allclose(float(g2), gamma - round(gamma), atol=1e-15)
    np.testing.assert_allclose(space.to_real(s2, L, g2), space.to_real(s, L, gamma), atol=ROUNDOFF_ABS)
    ds = s2[:, None] - s2[None]
    got = np.asarray(space.minimum_image(ds, L, g2)).reshape(-1, 2)
    want, gap = nearest_image(np.asarray(ds).reshape(-1, 2), L, float(g2))
    ok = (np.linalg.norm(want, axis=-1) < 0.5 * L * (1 - 1e-9)) & (gap > 1e-9 * L)
    np.testing.assert_allclose(got[ok], want[ok], atol=POSITION_ABS)


def test_remap_batched():
    s = jnp.asarray(np.random.default_rng(8).uniform(0, 1, (2, 5, 2)))
    g = jnp.asarray([0.8, -0.2])
    s2, g2 = space.remap(s, g)
    np.testing.assert_allclose(g2, [-0.2, -0.2], atol=1e-15)
    np.testing.assert_array_equal(s2[1], s[1])
    np.testing.assert_allclose(space.to_real(s2, 3.0, g2), space.to_real(s, 3.0, g), atol=1e-13)


def test_the_gamma0_check_refuses_beyond_half():
    """The one γ0 check (jamshear.protocol.check_gamma0): [0, 1/2], or (0, 1/2] for AQS."""
    from jamshear.checks import ParameterError
    from jamshear.protocol import check_gamma0

    check_gamma0(0.0)
    check_gamma0([0.5, 0.1])
    check_gamma0(0.5, positive=True)
    for bad in [0.51, -0.1, 2.0, [0.1, 0.6]]:
        with pytest.raises(ParameterError, match="gamma0"):
            check_gamma0(bad)
    with pytest.raises(ParameterError, match="gamma0=0"):
        check_gamma0(0.0, positive=True)


def test_jax_md_space_displacement_with_box_per_call():
    L = 10.0
    sp = space.jax_md_space(L)
    a, b = jnp.array([0.05, 0.02]), jnp.array([0.95, 0.97])
    dr = sp.displacement(a, b, box=space.sheared_box(L, 0.3))
    np.testing.assert_allclose(dr, space.minimum_image(a - b, L, 0.3), atol=ROUNDOFF_ABS)


# ------------------------------------------------------------------ property-based

finite = dict(allow_nan=False, allow_infinity=False)
coords = st.lists(st.tuples(st.floats(-3, 3, **finite), st.floats(-3, 3, **finite)),
                  min_size=1, max_size=8)


@settings(max_examples=60, deadline=None)
@given(s=coords, L=st.floats(1.0, 100.0, **finite), g=st.floats(-0.5, 0.5, **finite))
def test_property_transform_round_trip(s, L, g):
    s = jnp.asarray(np.array(s, np.float64))
    r = space.to_real(s, L, g)
    np.testing.assert_allclose(space.to_fractional(r, L, g), s, rtol=0, atol=1e-13)
    np.testing.assert_allclose(r[:, 1], L * s[:, 1], rtol=EXACT_REL)
    np.testing.assert_allclose(space.to_nonaffine(s, L)[:, 0], r[:, 0] - g * r[:, 1],
                               rtol=0, atol=ROUNDOFF_ABS * L)


@settings(max_examples=60, deadline=None)
@given(ds=coords, L=st.floats(1.0, 100.0, **finite), g=st.floats(-0.5, 0.5, **finite))
def test_property_minimum_image(ds, L, g):
    ds = np.array(ds, np.float64)
    got = np.asarray(space.minimum_image(jnp.asarray(ds), L, g))
    assert np.all(np.abs(got) <= 0.5 * L * (1 + 1e-12))
    assert is_lattice_vector(got, ds, L, g, tol=1e-8)
    want, gap = nearest_image(ds, L, g)
    ok = (np.linalg.norm(want, axis=-1) < 0.5 * L * (1 - 1e-9)) & (gap > 1e-9 * L)
    np.testing.assert_allclose(got[ok], want[ok], rtol=0, atol=POSITION_ABS * L)
    # minimum image depends only on the lattice: shifting by whole periods changes nothing
    shifted = np.asarray(space.minimum_image(jnp.asarray(ds + np.array([2.0, -1.0])), L, g))
    inside = np.all(np.abs(got) < 0.5 * L * (1 - 1e-9), axis=-1)  # no rounding tie
    np.testing.assert_allclose(shifted[inside], got[inside], rtol=0, atol=POSITION_ABS * L)
