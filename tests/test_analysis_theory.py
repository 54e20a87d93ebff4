"""First-order theory G'_T, G''_T (Eqs. 14, 15): Born identity, brute force, linear response."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jamshear import energy, pairs as pairs_mod
from jamshear.analysis import moduli, theory
from tolerances import AUTODIFF_REL, ROUNDOFF_REL

# Brute force at γ0 = 1e-6: the first neglected terms are O(γ0²) relative (second-order
# terms only feed harmonics 0 and 2), far below this; round-off is ~1e-10 of σ ~ γ0.
BRUTE_FORCE_REL = 1e-7
# Linear response: the reference is an independent dense-Hessian code (same formulae).
LINEAR_RESPONSE_REL = 1e-8


@pytest.fixture(scope="module")
def packing(reference_packing):
    p = reference_packing
    R = jnp.asarray(p["positions"])
    pl = theory.centre_pairs(R, p["diameters"], p["L"])
    assert not bool(pl.overflow)
    return R, jnp.asarray(p["diameters"]), p["L"], pl


def random_loop(R, scale, seed):
    rng = np.random.default_rng(seed)
    return (jnp.asarray(rng.normal(size=R.shape) * scale),
            jnp.asarray(rng.normal(size=R.shape) * scale))


def test_affine_part_is_autodiff_born_modulus(packing):
    R, d, L, pl = packing
    a1, b1 = random_loop(R, 1e-3, 0)
    t = theory.theory_moduli(R, a1, b1, d, L, 0.01, pairs=pl)
    s = R / L
    u2 = jax.grad(jax.grad(lambda g: energy.energy(s, pl, L, g)))(0.0) / L**2
    assert abs(t.G_T1 + t.G_T2 - u2) <= AUTODIFF_REL * abs(u2)
    assert abs(t.G_T1 + t.G_T2 - energy.born_modulus(s, pl, L, 0.0)) <= AUTODIFF_REL * abs(u2)
    # Wider pair list (more non-contacting candidates) changes nothing
    wide = pairs_mod.build(s, d, L, 0.0, 1.5, 2048)
    t2 = theory.theory_moduli(R, a1, b1, d, L, 0.01, pairs=wide)
    np.testing.assert_allclose(np.array(t2[:8]), np.array(t[:8]), rtol=ROUNDOFF_REL, atol=1e-15)


def brute_force(R, a1, b1, L, g0, pl, m=64):
    """Exact σ(θ) along r̃ = R + a1 sin θ + b1 cos θ with γ = γ0 sin θ, projected."""
    th = moduli.phase_grid(m)
    sig = []
    for t in np.asarray(th):
        s = (R + a1 * np.sin(t) + b1 * np.cos(t)) / L
        sig.append(energy.shear_stress(s, pl, L, g0 * np.sin(t)))
    return moduli.harmonics(jnp.stack(sig), g0, 2)


@pytest.mark.parametrize("off_equilibrium", [False, True])
def test_theory_equals_brute_force_projection(packing, off_equilibrium):
    R, d, L, pl = packing
    if off_equilibrium:  # centres away from force balance, so that G'_T3 ≠ 0 too
        R = R + jnp.asarray(np.random.default_rng(7).normal(size=R.shape) * 2e-3)
        _, _, _, overlap, _ = energy.pair_terms(R / L, pl, L, 0.0)
        assert float(jnp.min(jnp.abs(jnp.where(pl.mask, overlap, 1.0)))) > 1e-5
    g0 = 1e-6
    a1, b1 = random_loop(R, 0.3 * g0, 1)
    t = theory.theory_moduli(R, a1, b1, d, L, g0, pairs=pl)
    gs, gl = brute_force(R, a1, b1, L, g0, pl)
    assert abs(gs[0] - t.G_T) <= BRUTE_FORCE_REL * abs(t.G_T)
    assert abs(gl[0] - t.Gpp_T) <= BRUTE_FORCE_REL * abs(t.Gpp_T)
    # each term well above the tolerance, so the comparison tests all of them
    assert abs(t.G_T4) > 1e-4 and abs(t.Gpp_T2) > 1e-4
    if off_equilibrium:
        assert abs(t.G_T3) > 1e-5 and abs(t.Gpp_T1) > 1e-5
    else:
        # Σ_j Ψ_ij R_ij = force on i = 0 at mechanical equilibrium: G'_T3 = G''_T1 = 0
        assert abs(t.G_T3) < 1e-11 and abs(t.Gpp_T1) < 1e-11
    # a_i → a_i + c (rigid translation of the loop) changes nothing
    t2 = theory.theory_moduli(R + 3.0, a1 + 0.1, b1 - 0.2, d, L, g0, pairs=pl)
    np.testing.assert_allclose(t2.G_T, t.G_T, rtol=1e-9)
    np.testing.assert_allclose(t2.Gpp_T, t.Gpp_T, rtol=1e-9)


def linear_response_loop(R, L, pl, omega, g0):
    """a1, b1 of the overdamped linear response: û = −(H + iωζ)⁻¹ Ξ γ0, ũ = Im(û e^{iθ})."""
    n = R.shape[0]

    def u(r, g):
        return energy.energy(r.reshape(n, 2) / L, pl, L, g)

    x = R.reshape(-1)
    H = np.asarray(jax.hessian(u)(x, 0.0))
    xi = np.asarray(jax.grad(jax.grad(u, argnums=1))(x, 0.0))
    uhat = -np.linalg.solve(H + 1j * omega * np.eye(2 * n), xi) * g0
    return jnp.asarray(uhat.real.reshape(n, 2)), jnp.asarray(uhat.imag.reshape(n, 2))


def test_theory_with_linear_response_loop_matches_reference(packing, reference_packing):
    R, d, L, pl = packing
    ref = reference_packing["ref"]["linear_response_steady"]
    g0 = 1e-7
    for omega, gp, gpp in zip(ref["omega"][:3], ref["G_storage"], ref["G_loss"]):
        a1, b1 = linear_response_loop(R, L, pl, omega, g0)
        t = theory.theory_moduli(R, a1, b1, d, L, g0, pairs=pl)
        assert abs(t.G_T - gp) <= LINEAR_RESPONSE_REL * gp, (omega, float(t.G_T), gp)
        assert abs(t.Gpp_T - gpp) <= LINEAR_RESPONSE_REL * gpp, (omega, float(t.Gpp_T), gpp)


def test_jit_vmap_and_batch_equal_loop(packing):
    R, d, L, pl = packing
    S = 3
    loops = [random_loop(R, 1e-4, 10 + i) for i in range(S)]
    A1 = jnp.stack([x[0] for x in loops])
    B1 = jnp.stack([x[1] for x in loops])
    g0 = jnp.array([1e-4, 2e-4, 5e-4])
    loop = [theory.theory_moduli(R, A1[i], B1[i], d, L, g0[i], pairs=pl) for i in range(S)]
    jitted = jax.jit(theory.theory_moduli)
    j0 = jitted(R, A1[0], B1[0], d, L, g0[0], 1.0, pl)
    np.testing.assert_allclose(np.array(j0[:8]), np.array(loop[0][:8]), rtol=ROUNDOFF_REL, atol=1e-16)
    v = jax.vmap(lambda a, b, g: theory.theory_moduli(R, a, b, d, L, g, pairs=pl))(A1, B1, g0)
    Rb = jnp.broadcast_to(R, (S,) + R.shape)
    batched = theory.theory_moduli(Rb, A1, B1, jnp.broadcast_to(d, (S,) + d.shape),
                                   jnp.full(S, L), g0)  # batched automatic pair list
    traced = jax.jit(lambda a, b: theory.theory_moduli(R, a, b, d, L, g0[0]))(A1[0], B1[0])
    assert not bool(traced.overflow)
    np.testing.assert_allclose(np.array(traced[:8]), np.array(loop[0][:8]), rtol=ROUNDOFF_REL, atol=1e-16)
    for q in range(8):
        want = np.array([float(t[q]) for t in loop])
        np.testing.assert_allclose(v[q], want, rtol=ROUNDOFF_REL, atol=1e-16)
        np.testing.assert_allclose(batched[q], want, rtol=ROUNDOFF_REL, atol=1e-16)


def test_pair_weights_split_sums_to_total(packing):
    R, d, L, pl = packing
    a1, b1 = random_loop(R, 1e-4, 5)
    t = theory.theory_moduli(R, a1, b1, d, L, 1e-4, pairs=pl)
    w = (jnp.arange(pl.i.shape[-1]) % 3 == 0).astype(float)
    t1 = theory.theory_moduli(R, a1, b1, d, L, 1e-4, pairs=pl, pair_weights=w)
    t2 = theory.theory_moduli(R, a1, b1, d, L, 1e-4, pairs=pl, pair_weights=1 - w)
    np.testing.assert_allclose(np.array(t1[:8]) + np.array(t2[:8]), np.array(t[:8]),
                               rtol=ROUNDOFF_REL, atol=1e-16)


def test_reconstructed_moduli_linear_loop_matches_theory(packing):
    R, d, L, pl = packing
    g0 = 1e-6
    a1, b1 = random_loop(R, 0.3 * g0, 1)
    t = theory.theory_moduli(R, a1, b1, d, L, g0, pairs=pl)
    gs, gl = theory.reconstructed_moduli(R, a1[None], b1[None], L, g0, pl, 1, n_points=64, K=2)
    assert abs(gs[0] - t.G_T) <= BRUTE_FORCE_REL * abs(t.G_T)
    assert abs(gl[0] - t.Gpp_T) <= BRUTE_FORCE_REL * abs(t.Gpp_T)
