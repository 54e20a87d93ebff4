"""The fast pair pass (jamshear.energy.pair_pass_complex) against the plain path
(jamshear.dynamics.overdamped.pair_pass, built on jamshear.energy)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jamshear import energy as E
from jamshear import engine as EN
from jamshear import pairs as P
from jamshear.dynamics import overdamped as OD
from tolerances import ROUNDOFF_REL

# Only the order of the per-particle force sums differs from the plain path: round-off
# of a sum of ~10 terms, relative to the largest force.
KERNEL_REL = 1e-13

SKIN = 0.3
CAP = 512  # pair slots per sample: > the ~4 list pairs per particle of n ≤ 96, so padding


def _packing(seed, n, phi, gamma):
    """Random (overlapping) bidisperse disks in a sheared box, fractional coordinates
    partly outside [0, 1) (the dynamics never wraps s), with its half pair list."""
    rng = np.random.default_rng(seed)
    d = np.concatenate([np.ones(n // 2), np.full(n // 2, 1 / 1.4)])
    L = np.sqrt(np.sum(np.pi * d**2 / 4) / phi)
    s = rng.uniform(-1.0, 2.0, (n, 2))
    pl = P.build(jnp.asarray(s), jnp.asarray(d), L, gamma, float(d.max()) + SKIN, CAP)
    assert not bool(pl.overflow)
    return s, d, L, pl


def _batch(seeds, n=96, phi=0.9, gammas=(0.31, -0.45, 0.0, 0.12)):
    out = [_packing(sd, n, phi, g) for sd, g in zip(seeds, gammas)]
    s = np.stack([o[0] for o in out])
    d = np.stack([o[1] for o in out])
    L = np.array([o[2] for o in out])
    g = np.array(gammas[: len(seeds)])
    pl = P.build(jnp.asarray(s), jnp.asarray(d), jnp.asarray(L), jnp.asarray(g),
                 float(d.max()) + SKIN, CAP)
    assert not bool(jnp.any(pl.overflow))
    return jnp.asarray(s), pl, jnp.asarray(L), jnp.asarray(g)


def _compare(s, pl, L, g, k):
    F0, sig0, c0 = OD.pair_pass(s, pl, L, g, k)
    F1, sig1, c1 = jax.jit(E.pair_pass_fast)(s, pl, L, g, k)
    assert F1.shape == F0.shape and sig1.shape == sig0.shape and c1.shape == c0.shape
    assert F1.dtype == jnp.float64
    np.testing.assert_array_equal(np.asarray(c1), np.asarray(c0))
    scale = np.max(np.abs(np.asarray(F0)))
    assert scale > 1e-3  # overlapping packings: the comparison is not vacuous
    assert np.max(np.abs(np.asarray(F1 - F0))) <= KERNEL_REL * scale
    np.testing.assert_allclose(np.asarray(sig1), np.asarray(sig0), rtol=KERNEL_REL, atol=0)
    return c0


def test_unbatched_sheared_packing_with_padding_and_boundary_pairs():
    s, d, L, pl = _packing(0, 96, 0.9, 0.37)
    n = s.shape[0]
    assert not bool(jnp.all(pl.mask))  # padding slots present
    ds = np.asarray(s[pl.i] - s[pl.j])[np.asarray(pl.mask)]
    assert np.any(np.abs(ds) > 0.5)  # pairs that are neighbours only through an image
    contact = _compare(jnp.asarray(s), pl, L, 0.37, 1.7)
    assert not np.any(np.asarray(contact)[~np.asarray(pl.mask)])
    assert np.all(np.asarray(pl.i)[~np.asarray(pl.mask)] == n - 1)
    assert 0 < int(np.sum(contact)) < int(pl.count)


@pytest.mark.parametrize("nb", [1, 3])
def test_batched_per_sample_box_strain_and_k(nb):
    s, pl, L, g = _batch(list(range(10, 10 + nb)))
    k = jnp.linspace(0.5, 2.0, nb)
    _compare(s, pl, L, g, k)


def test_two_batch_axes_and_scalar_parameters():
    s, pl, L, g = _batch([3, 4, 5, 6])
    shape2 = (2, 2)
    s2 = s.reshape(shape2 + s.shape[1:])
    pl2 = jax.tree_util.tree_map(lambda x: x.reshape(shape2 + x.shape[1:]), pl)
    _compare(s2, pl2, L.reshape(shape2), g.reshape(shape2), 1.0)
    # one strain for all samples, given as a Python scalar
    _compare(s, pl, L, 0.2, 1.0)


def test_forces_are_the_negative_gradient_of_the_energy():
    """Independent of the plain path: F = −∂U/∂r, with ∂U/∂s = Bᵀ ∂U/∂r."""

    s, d, L, pl = _packing(7, 96, 0.92, -0.21)
    s = jnp.asarray(s)
    gamma = -0.21
    grad_s = jax.grad(lambda x: E.energy(x, pl, L, gamma, 1.0))(s)
    # ∂U/∂r = B⁻ᵀ ∂U/∂s with B = L [[1, γ], [0, 1]]
    gx = grad_s[:, 0] / L
    gy = (grad_s[:, 1] - gamma * grad_s[:, 0]) / L
    F, _, _ = E.pair_pass_fast(s, pl, L, gamma, 1.0)
    scale = float(jnp.max(jnp.abs(F)))
    assert float(jnp.max(jnp.abs(F + jnp.stack([gx, gy], -1)))) <= 1e-12 * scale


def test_stepper_with_kernel_matches_plain_stepper(monkeypatch):
    """The stepper as shipped (energy.pair_pass_complex) and the same stepper on the
    plain path (overdamped.pair_pass) give one batched trajectory to round-off, rebuilds
    included."""
    s, pl, L, g = _batch([21, 22], phi=0.88)
    nb = s.shape[0]
    d = jnp.asarray(np.broadcast_to(np.concatenate([np.ones(48), np.full(48, 1 / 1.4)]),
                                    (nb, 96)))
    system = OD.System(L, d, jnp.array([0.3, 0.05]), jnp.ones(nb), jnp.ones(nb))
    lp = OD.ListParams(1.0, 0.1, CAP)

    def trajectory():
        st = OD.overdamped(40, 0.05, lp)
        state = st.init(s, system)

        def body(_, c):
            state, rebuilt, sig = c
            state, aux, _ = EN.batch_step(st)(state, system)
            return state, rebuilt + jnp.any(aux.rebuilt), sig + aux.sigma

        return jax.jit(lambda x: jax.lax.fori_loop(0, 30, body, (x, 0, jnp.zeros(nb))))(state)

    s0, rebuilt0, sig0 = trajectory()
    calls = []

    def plain(s, pairs, L, gamma, k):
        calls.append(1)
        force, sigma, contact = OD.pair_pass(s, pairs, L, gamma, k)
        return jax.lax.complex(force[..., 0], force[..., 1]), sigma, contact, None

    monkeypatch.setattr(E, "pair_pass_complex", plain)
    s1, rebuilt1, sig1 = trajectory()
    assert calls  # the stepper did go through the plain path
    assert int(rebuilt0) >= 1 and int(rebuilt1) == int(rebuilt0)
    assert float(jnp.max(jnp.abs(s1.s - s0.s))) <= 1e-12
    np.testing.assert_allclose(np.asarray(sig1), np.asarray(sig0), rtol=ROUNDOFF_REL)
    assert float(jnp.max(jnp.abs(s1.s - s))) > 1e-6  # the particles did move


def test_contact_test_at_the_contact_distance():
    """``c > 0`` (kernel) and ``δ > 0`` (plain path) agree for pairs within a few ulps of
    touching, including pairs where a test on ``r² < d_ij²`` would answer otherwise."""
    n = 512
    L = 100.0
    d = np.tile([1.0, 1 / 1.4], n // 2)  # d_ij = 0.857..., not a power of two
    dij = 0.5 * (1.0 + 1 / 1.4)
    rng = np.random.default_rng(3)
    eps = np.finfo(float).eps
    sep = dij * (1.0 + eps * rng.integers(-4, 5, n // 2))
    ang = rng.uniform(0, 2 * np.pi, n // 2)
    centres = np.stack(np.meshgrid(np.arange(16), np.arange(16)), -1).reshape(-1, 2) * 6.0 + 3.0
    r = np.empty((n, 2))
    r[0::2] = centres
    r[1::2] = centres + sep[:, None] * np.stack([np.cos(ang), np.sin(ang)], -1)
    s = jnp.asarray(r / L)
    pl = P.build(s, jnp.asarray(d), L, 0.0, 1.3, 512)
    assert int(pl.count) == n // 2
    F0, sig0, c0 = OD.pair_pass(s, pl, L, 0.0, 1.0)
    F1, sig1, c1 = E.pair_pass_fast(s, pl, L, 0.0, 1.0)
    np.testing.assert_array_equal(np.asarray(c1), np.asarray(c0))
    np.testing.assert_array_equal(np.asarray(F1), np.asarray(F0))
    c0 = np.asarray(c0)[np.asarray(pl.mask)]
    assert 0 < int(np.sum(c0)) < n // 2  # both outcomes occur
    # the squared-distance test disagrees with δ > 0 for some of these pairs
    ds = np.asarray(s)[np.asarray(pl.i)] - np.asarray(s)[np.asarray(pl.j)]
    ds = (ds - np.round(ds))[np.asarray(pl.mask)] * L
    r2 = ds[:, 0] ** 2 + ds[:, 1] ** 2
    assert np.any((r2 < dij * dij) != c0)


def test_per_pair_stress_of_the_kernel():
    """The kernel's per-pair stress σ_p equals x y U'(r)/(r L²) from the energy module
    (independent formula) to round-off, vanishes off contact, and sums to σ."""

    s, pl, L, g = _batch([31, 32, 33])
    k = jnp.array([1.0, 0.7, 1.3])
    F, sigma, contact, pair_sigma = jax.jit(E.pair_pass_complex)(s, pl, L, g, k)
    dr, r, du, _, _ = E.pair_terms(s, pl, L, g, k)
    want = np.asarray(dr[..., 0] * dr[..., 1] * du / r / L[:, None] ** 2)
    got = np.asarray(pair_sigma)
    scale = np.max(np.abs(want))
    assert scale > 0 and np.max(np.abs(got - want)) <= 1e-13 * scale
    assert np.all(got[~np.asarray(contact)] == 0)
    np.testing.assert_allclose(got.sum(-1), np.asarray(sigma), rtol=ROUNDOFF_REL)
    F_plain, _, _ = OD.pair_pass(s, pl, L, g, k)
    np.testing.assert_allclose(np.asarray(F.real), np.asarray(F_plain[..., 0]), atol=1e-13)


def test_overlaps_of_the_kernel():
    """The overlaps ``d_ij − r`` that the one-sample kernel returns for the adaptive
    stepper equal those of the energy module's separations (independent path), their sign
    is the contact state, and the other outputs are :func:`pair_pass_complex`'s."""
    s, pl, L, g = _batch([51])
    one = jax.tree.map(lambda a: a[0], pl)
    out = jax.jit(E.pair_pass_overlaps)(s[0], one, L[0], g[0], 0.8)
    ref = jax.jit(E.pair_pass_complex)(s[0], one, L[0], g[0], 0.8)
    for a, b in zip(out[:4], ref):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    dr = np.asarray(E.separations(s[0], one, L[0], g[0]))
    mask = np.asarray(one.mask)
    want = (np.asarray(one.dij) - np.linalg.norm(dr, axis=-1))[mask]
    got = np.asarray(out[4])[mask]
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-14)
    np.testing.assert_array_equal(got > 0, np.asarray(out[2])[mask])
    assert 0 < np.sum(got > 0) < mask.sum()


def test_flat_batch_mode_equals_the_sample_map():
    """``batch_mode="flat"`` (one system with offset indices, the default off CPU) gives
    the numbers of the per-sample map to round-off: per-sample boxes, strains and k."""
    s, pl, L, g = _batch([41, 42, 43, 44])
    k = jnp.array([1.0, 0.6, 1.4, 2.0])
    out_map = jax.jit(lambda *a: E.pair_pass_complex(*a, batch_mode="map"))(s, pl, L, g, k)
    out_flat = jax.jit(lambda *a: E.pair_pass_complex(*a, batch_mode="flat"))(s, pl, L, g, k)
    F0, sig0, c0, ps0 = (np.asarray(x) for x in out_map)
    F1, sig1, c1, ps1 = (np.asarray(x) for x in out_flat)
    np.testing.assert_array_equal(c1, c0)
    scale = np.max(np.abs(F0))
    assert scale > 1e-3 and np.max(np.abs(F1 - F0)) <= KERNEL_REL * scale
    np.testing.assert_allclose(sig1, sig0, rtol=KERNEL_REL)
    np.testing.assert_allclose(ps1, ps0, rtol=KERNEL_REL, atol=0)
    # samples differ (else the offsets would not be exercised)
    assert len(set(np.round(sig0, 12))) == 4
    with pytest.raises(ValueError, match="batch_mode"):
        E.pair_pass_complex(s, pl, L, g, k, batch_mode="vmap")
    # the default on this (CPU) backend is the map
    assert jax.default_backend() != "cpu" or np.array_equal(
        np.asarray(jax.jit(E.pair_pass_complex)(s, pl, L, g, k)[0]), F0)
