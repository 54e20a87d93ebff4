"""Gradients in float64: ``check_grads`` of energy and stress in γ (orders 1, 2; fwd, rev),
σ = (1/L²) ∂U/∂γ, and ∂G_static/∂k, ∂G_static/∂d_i against finite differences."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

from jamshear import energy as E
from jamshear.analysis import linear as LR
from tolerances import AUTODIFF_REL, REFERENCE_STATIC_REL

EPS = 1e-6  # finite-difference step in γ for check_grads
# check_grads' own FD at eps = 1e-6 of a piecewise quadratic: round-off / eps² for order 2
CHECK_TOL = 1e-5
# central FD of G_static in k or d_i, h = 1e-6: truncation O(h²) ≪ round-off ~ 1e-10 / h
FD_REL = 1e-6


@pytest.fixture(scope="module")
def system(reference_packing):
    p = reference_packing
    L = p["L"]
    s = jnp.asarray(p["positions"] / L)
    pl, contact, ratt, keep = LR.prepare_pairs(s, p["diameters"], L)
    return dict(s=s, L=L, pl=pl, d=jnp.asarray(p["diameters"]), ratt=jnp.asarray(ratt),
                keep=jnp.asarray(keep), ref=p["ref"])


def _min_gap(system, gamma):
    _, r, _, overlap, _ = E.pair_terms(system["s"], system["pl"], system["L"], gamma)
    return float(jnp.min(jnp.where(system["pl"].mask, jnp.abs(overlap), jnp.inf)))


@pytest.mark.parametrize("gamma", [0.0, 0.03])
def test_check_grads_energy_and_stress_in_gamma(system, gamma):
    s, pl, L = system["s"], system["pl"], system["L"]
    # a valid point: a strain change eps moves r_ij by ≤ |y_ij| eps ≤ r_list eps, so no
    # pair may sit within a few such steps of its contact distance (smallest gap: 3e-5)
    assert _min_gap(system, gamma) > 10 * EPS

    def U(g):
        return E.energy(s, pl, L, g)

    def sigma(g):
        return E.shear_stress(s, pl, L, g)

    g = jnp.asarray(gamma)
    # order=2 checks the first derivatives too (check_grads recurses through orders 1, 2)
    for f in (jax.jit(U), jax.jit(sigma)):
        check_grads(f, (g,), order=2, modes=("fwd", "rev"), eps=EPS,
                    atol=CHECK_TOL, rtol=CHECK_TOL)
    # the identities the check rests on: σ = (1/L²) ∂U/∂γ, Born = (1/L²) ∂²U/∂γ²
    assert abs(jax.grad(U)(g) / L**2 - sigma(g)) <= AUTODIFF_REL * abs(sigma(g))
    born = E.born_modulus(s, pl, L, g)
    assert abs(jax.grad(jax.grad(U))(g) / L**2 - born) <= AUTODIFF_REL * abs(born)


def test_stress_against_reference(system):
    sigma = E.shear_stress(system["s"], system["pl"], system["L"], 0.0)
    ref = system["ref"]["static"]["sigma_at_gamma0"]
    assert abs(sigma - ref) <= REFERENCE_STATIC_REL * abs(ref)


@pytest.fixture(scope="module")
def g_static(system):
    """``(f, value_and_grad f)`` of ``f(d, k) = G_static`` (one compilation each)."""

    def f(d, k):
        return LR.static_modulus(system["s"], d, system["pl"], system["L"], system["ratt"],
                                 system["keep"], 0.0, k)

    return jax.jit(f), jax.jit(jax.value_and_grad(f, argnums=(0, 1)))


def test_g_static_gradient_in_k(system, g_static):
    """U ∝ k, so G_static ∝ k: ∂G/∂k = G/k exactly; also central differences."""
    f, vg = g_static
    d, k = system["d"], 1.3
    g, (_, dk) = vg(d, k)
    assert abs(dk - g / k) <= 1e-10 * abs(g / k)
    h = 1e-6
    fd = (f(d, k + h) - f(d, k - h)) / (2 * h)
    assert abs(dk - fd) <= FD_REL * abs(dk)


def test_g_static_gradient_in_diameters(system, g_static):
    """Reverse-mode ∂G_static/∂d (through H, Ξ, G_aff and the solve) against central
    differences along a random direction and along two single diameters."""
    f, vg = g_static
    d = system["d"]
    # contacts keep their set under δd ≤ h (smallest |overlap| 3e-5 ≫ h)
    assert _min_gap(system, 0.0) > 10 * 1e-6
    _, (grad, _) = vg(d, 1.0)
    assert np.all(np.isfinite(grad))
    rng = np.random.default_rng(3)
    v = jnp.asarray(rng.normal(size=d.shape))
    dirs = [v / jnp.linalg.norm(v)]
    for i in (0, int(jnp.argmax(jnp.abs(grad)))):
        dirs.append(jnp.zeros_like(d).at[i].set(1.0))
    h = 1e-6
    for u in dirs:
        fd = (f(d + h * u, 1.0) - f(d - h * u, 1.0)) / (2 * h)
        assert abs(grad @ u - fd) <= FD_REL * max(abs(fd), 1e-3 * float(jnp.max(jnp.abs(grad))))
