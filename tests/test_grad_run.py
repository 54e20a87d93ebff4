"""Gradients through a short oscillatory run and through the relaxation (jamshear.grad).

References: central finite differences of the same function (run), the engine
jamshear.oscillatory.run (same Euler scheme with list rebuilds), the independent static
modulus of tests/data/reference, and the compiled memory of the reverse pass.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jamshear import grad as G
from jamshear.checks import ParameterError
from jamshear.protocol import steps_per_cycle

OMEGA, DT, CYCLES, GAMMA0 = 0.1, 0.05, 2, 1e-3


@pytest.fixture(scope="module")
def setup(reference_packing):
    L = reference_packing["L"]
    s0 = jnp.asarray(reference_packing["positions"] / L)
    dia = jnp.asarray(reference_packing["diameters"])
    pl = G.fixed_pairs(s0, dia, L, 0.3)
    n = steps_per_cycle(OMEGA, DT)

    def g_storage(g0, k):
        return G._run(s0, dia, L, g0, k, pl, n, CYCLES, 2 * np.pi / (OMEGA * n), 1.0).G_storage

    return dict(L=L, s0=s0, dia=dia, pl=pl, f=jax.jit(g_storage), ref=reference_packing)


def test_run_gradient_matches_finite_differences(setup):
    """d G'/d γ0 and d G'/d k through 2 514 Euler steps (γ0 = 1e-3, contacts change).
    Measured: γ0 rel. 5e-7 (h = 1e-5 γ0; larger h: O(h²) from contact kinks), k rel.
    8e-10 (h = 1e-4)."""
    f = setup["f"]
    dg, dk = jax.jit(jax.grad(f, argnums=(0, 1)))(GAMMA0, 1.0)
    h = 1e-5 * GAMMA0
    fd_g = (f(GAMMA0 + h, 1.0) - f(GAMMA0 - h, 1.0)) / (2 * h)
    fd_k = (f(GAMMA0, 1.0 + 1e-4) - f(GAMMA0, 1.0 - 1e-4)) / 2e-4
    np.testing.assert_allclose(dg, fd_g, rtol=1e-5)
    np.testing.assert_allclose(dk, fd_k, rtol=1e-7)
    # forward mode agrees with reverse mode (both through jax.checkpoint)
    _, tg = jax.jvp(lambda g: f(g, 1.0), (GAMMA0,), (1.0,))
    np.testing.assert_allclose(tg, dg, rtol=1e-10)


def test_run_matches_engine(setup):
    from jamshear.io import Packings
    from jamshear.oscillatory import make_config, run

    ref = setup["ref"]
    L = setup["L"]
    pk = Packings(ref["positions"][None], ref["diameters"][None], np.array([L]),
                  np.array([np.sum(np.pi * ref["diameters"] ** 2 / 4) / L**2]))
    res = run(pk, make_config(GAMMA0, OMEGA, samples=1, dt=DT, cycles=CYCLES,
                              integrator="euler"), progress=False)  # grad's scheme
    g = G.storage_modulus(setup["s0"], setup["dia"], L, GAMMA0, OMEGA, 1.0, CYCLES, DT,
                          setup["pl"])
    np.testing.assert_allclose(g, res.data["G_storage"][0], rtol=1e-9)


def test_reverse_memory_is_bounded_by_checkpointing(setup):
    """Temporary memory of the reverse pass grows by about one state per cycle, not by
    one cycle of residuals (measured: +4 kB per cycle on a 32 MB base)."""
    s0, dia, L, pl = setup["s0"], setup["dia"], setup["L"], setup["pl"]

    def temp(cycles):
        f = jax.grad(lambda g: G._run(s0, dia, L, g, 1.0, pl, 64, cycles, 0.05, 1.0).G_storage)
        return jax.jit(f).lower(1e-3).compile().memory_analysis().temp_size_in_bytes

    t2, t8 = temp(2), temp(8)
    assert t8 - t2 < 6 * 4 * s0.size * 8  # ≤ 4 state copies per extra cycle


def test_stale_fixed_list_is_refused(setup):
    s0, dia, L = setup["s0"], setup["dia"], setup["L"]
    pl = G.fixed_pairs(s0, dia, L, 0.01)
    with pytest.raises(ParameterError, match="stale"):
        G.storage_modulus(s0, dia, L, 0.05, 0.5, 1.0, 1, DT, pl, skin=0.01)


def test_static_modulus_gradient_through_relaxation(setup):
    """Implicit differentiation of the minimum: d G_static / d ρ (size ratio at fixed φ)
    against central differences of re-relaxed packings. Measured rel. ≈ 1e-6 (N = 64)."""
    ref = setup["ref"]
    n = ref["diameters"].size
    big = ref["diameters"][:n // 2].max()
    assert np.all(ref["diameters"][:n // 2] == big)
    phi = np.sum(np.pi * ref["diameters"] ** 2 / 4) / setup["L"] ** 2

    def diam(rho):
        return jnp.concatenate([jnp.full(n // 2, big), jnp.full(n // 2, big) / rho])

    def box(rho):
        return jnp.sqrt(jnp.sum(jnp.pi * diam(rho) ** 2 / 4) / phi)

    rho0 = float(big / ref["diameters"][-1])
    rel = G.relaxed_state(setup["s0"], diam(rho0), float(box(rho0)))

    def gstat(rho, rel):
        return G.static_modulus_relaxed(rel.s, diam(rho), box(rho), rel.pairs, rel.rattler,
                                        rel.keep)[0]

    g0, dg = jax.jit(jax.value_and_grad(gstat))(rho0, rel)
    np.testing.assert_allclose(g0, ref["ref"]["static"]["G_static"], rtol=1e-7)
    h = 1e-5
    gp, gm = (gstat(rho0 + e, G.relaxed_state(rel.s, diam(rho0 + e), float(box(rho0 + e))))
              for e in (h, -h))
    np.testing.assert_allclose(dg, (gp - gm) / (2 * h), rtol=1e-4)
