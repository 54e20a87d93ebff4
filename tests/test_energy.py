"""Harmonic contacts: energy, forces, stress, pressure, Born term (docs/model.md §1, §5, §12).

Each identity is checked against something independent of the code under test: finite
differences, autodiff of the energy, a brute-force NumPy evaluation over all periodic
images, or an analytic lattice.
"""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jamshear import energy as E
from jamshear import pairs as P
from jamshear import space
from tolerances import (AUTODIFF_REL, BATCHED_ABS, BATCHED_REL, EXACT_REL, FD_FORCE_ABS,
                        FEW_OPS_REL, ROUNDOFF_ABS, ROUNDOFF_REL)

R_LIST = 1.0 + 0.5  # largest diameter + skin


def overlapped(n=40, phi=0.92, gamma=0.0, seed=0):
    """Random (unrelaxed, heavily overlapping) bidisperse configuration and its list."""
    rng = np.random.default_rng(seed)
    d = np.where(np.arange(n) < n // 2, 1.0, 1 / 1.4)
    L = float(np.sqrt(np.sum(np.pi * d**2 / 4) / phi))
    s = rng.uniform(0, 1, (n, 2)) + rng.integers(-2, 3, (n, 2))  # unwrapped on purpose
    pl = P.build(jnp.asarray(s), jnp.asarray(d), L, gamma, R_LIST, 1024)
    assert not bool(pl.overflow)
    return jnp.asarray(s), jnp.asarray(d), L, pl


def brute_force(s, d, L, gamma, k=1.0):
    """NumPy energy and σ over all pairs i < j and all images within reach."""
    s, d = np.asarray(s), np.asarray(d)
    B = L * np.array([[1.0, gamma], [0.0, 1.0]])
    offs = np.array(list(itertools.product(range(-2, 3), repeat=2)), float)
    u = sig = 0.0
    for i, j in itertools.combinations(range(len(s)), 2):
        ds = s[i] - s[j]
        dr = (ds - np.round(ds) + offs) @ B.T
        r = np.linalg.norm(dr, axis=-1)
        dij = 0.5 * (d[i] + d[j])
        for (x, y), rr in zip(dr, r):
            if rr < dij:
                u += 0.5 * k * (dij - rr) ** 2
                sig += x * y * (-k * (dij - rr)) / rr
    return u, sig / L**2


@pytest.mark.parametrize("gamma", [0.0, 0.21, -0.5])
def test_energy_and_stress_match_brute_force(gamma):
    s, d, L, pl = overlapped(gamma=gamma, seed=1)
    u, sig = brute_force(s, d, L, gamma, k=2.5)
    assert u > 1.0
    np.testing.assert_allclose(E.energy(s, pl, L, gamma, 2.5), u, rtol=ROUNDOFF_REL)
    np.testing.assert_allclose(E.shear_stress(s, pl, L, gamma, 2.5), sig, rtol=1e-10)


@pytest.mark.parametrize("gamma", [0.0, 0.37])
def test_forces_against_finite_differences(gamma):
    s, d, L, pl = overlapped(n=24, gamma=gamma, seed=2)
    r0 = space.to_real(s, L, gamma)
    u_of_r = jax.jit(lambda r: E.energy(space.to_fractional(r, L, gamma), pl, L, gamma))
    h = 1e-6
    n = r0.shape[0]
    eye = jnp.eye(2 * n).reshape(2 * n, n, 2) * h
    up = jax.vmap(u_of_r)(r0 + eye)
    dn = jax.vmap(u_of_r)(r0 - eye)
    fd = -((up - dn) / (2 * h)).reshape(n, 2)
    f = E.forces(s, pl, L, gamma)
    assert float(jnp.max(jnp.abs(f))) > 0.1
    np.testing.assert_allclose(f, fd, rtol=0, atol=FD_FORCE_ABS)
    np.testing.assert_allclose(jnp.sum(f, axis=0), 0.0, atol=ROUNDOFF_ABS)  # Newton's third law


@pytest.mark.parametrize("gamma", [0.0, 0.12, -0.45])
def test_stress_is_strain_derivative_of_energy(gamma):
    s, d, L, pl = overlapped(seed=3, gamma=gamma)
    dudg = jax.grad(E.energy, argnums=3)(s, pl, L, jnp.asarray(gamma))
    sig = E.shear_stress(s, pl, L, gamma)
    assert abs(float(sig)) > 1e-3
    np.testing.assert_allclose(sig, dudg / L**2, rtol=AUTODIFF_REL)


@pytest.mark.parametrize("gamma", [0.0, 0.12, -0.45])
def test_born_modulus_is_second_strain_derivative(gamma):
    s, d, L, pl = overlapped(seed=4, gamma=gamma)
    d2 = jax.grad(jax.grad(E.energy, argnums=3), argnums=3)(s, pl, L, jnp.asarray(gamma))
    np.testing.assert_allclose(E.born_modulus(s, pl, L, gamma), d2 / L**2, rtol=AUTODIFF_REL)


def test_grad_wrt_fractional_is_true_gradient():
    """docs/model.md §12: ∂U/∂s = Bᵀ ∂U/∂r = −Bᵀ F (not the real-space gradient jax-md's
    ``space.transform`` JVP would give), confirmed by finite differences in s."""
    gamma = 0.3
    s, d, L, pl = overlapped(n=20, seed=5, gamma=gamma)
    g = jax.grad(E.energy)(s, pl, L, gamma)
    B = space.sheared_box(L, gamma)
    want = -E.forces(s, pl, L, gamma) @ B  # row-wise Bᵀ(−F)
    np.testing.assert_allclose(g, want, rtol=ROUNDOFF_REL, atol=ROUNDOFF_ABS)
    h = 1e-7
    n = s.shape[0]
    eye = jnp.eye(2 * n).reshape(2 * n, n, 2) * h
    f = jax.vmap(lambda x: E.energy(x, pl, L, gamma))
    fd = ((f(s + eye) - f(s - eye)) / (2 * h)).reshape(n, 2)
    np.testing.assert_allclose(g, fd, atol=FD_FORCE_ABS * L)


def test_energy_invariant_under_translation():
    gamma = 0.27
    s, d, L, pl = overlapped(seed=6, gamma=gamma)
    u0 = E.energy(s, pl, L, gamma)
    f0 = E.forces(s, pl, L, gamma)
    for shift in [(0.37, 0.0), (0.0, 5.3), (-3.1, 2.9)]:
        c = space.to_fractional(jnp.asarray(shift), L, gamma)
        s2 = jnp.mod(s + c, 1.0)  # wrapped: crosses x and y boundaries
        pl2 = P.build(s2, d, L, gamma, R_LIST, 1024)
        np.testing.assert_allclose(E.energy(s2, pl2, L, gamma), u0, rtol=ROUNDOFF_REL)
        np.testing.assert_allclose(E.forces(s2, pl2, L, gamma), f0, atol=ROUNDOFF_ABS)


@pytest.mark.parametrize("gamma", [0.0, 0.2])
def test_pressure_is_area_derivative(gamma):
    """P = −∂U/∂A at fixed s, A = L² (central difference in L)."""
    s, d, L, pl = overlapped(seed=7, gamma=gamma)
    h = 1e-6
    dudl = (E.energy(s, pl, L + h, gamma) - E.energy(s, pl, L - h, gamma)) / (2 * h)
    p = E.pressure(s, pl, L, gamma)
    assert float(p) > 0.01
    np.testing.assert_allclose(p, -dudl / (2 * L), rtol=1e-7)


def square_lattice(m=6, a=1.0, delta=0.02):
    """m × m square lattice of spacing a, disks of diameter a + δ: 4 contacts each."""
    n = m * m
    g = (np.stack(np.meshgrid(np.arange(m), np.arange(m), indexing="ij"), -1).reshape(n, 2)
         + 0.5) / m
    d = np.full(n, a + delta)
    L = m * a
    pl = P.build(jnp.asarray(g), jnp.asarray(d), L, 0.0, 1.3 * a, 512)
    return jnp.asarray(g), jnp.asarray(d), L, pl


def test_square_lattice_analytic():
    """U = N k δ², σ = 0, P = N a k δ / L², G_aff = −N k δ a / L² (pairs along y give
    U' y²/r = −k δ a; along x nothing); z = 4, no rattlers, F = 0."""
    k, a, delta = 1.7, 1.0, 0.02
    s, d, L, pl = square_lattice(a=a, delta=delta)
    n = s.shape[0]
    np.testing.assert_allclose(E.energy(s, pl, L, 0.0, k), n * k * delta**2, rtol=ROUNDOFF_REL)
    np.testing.assert_allclose(E.shear_stress(s, pl, L, 0.0, k), 0.0, atol=1e-15)
    np.testing.assert_allclose(E.pressure(s, pl, L, 0.0, k), n * a * k * delta / L**2, rtol=ROUNDOFF_REL)
    np.testing.assert_allclose(E.born_modulus(s, pl, L, 0.0, k), -n * k * delta * a / L**2,
                               rtol=ROUNDOFF_REL)
    np.testing.assert_allclose(E.forces(s, pl, L, 0.0, k), 0.0, atol=1e-14)
    contact = E.contact_mask(s, pl, L, 0.0)
    np.testing.assert_array_equal(E.contacts_per_particle(contact, pl, n), 4)
    z, nr, nc = E.contact_number(contact, pl, n)
    assert (float(z), int(nr), int(nc)) == (4.0, 0, 2 * n)


def test_rattler_removed_iteratively():
    """Shrink one lattice disk: it has no contacts (rattler); its 4 neighbours keep 3."""
    s, d, L, pl = square_lattice()
    n = s.shape[0]
    d = d.at[7].set(0.5)
    pl = P.build(s, d, L, 0.0, 1.3, 512)
    contact = E.contact_mask(s, pl, L, 0.0)
    ratt = E.rattlers(contact, pl, n)
    assert np.flatnonzero(np.asarray(ratt)).tolist() == [7]
    z, nr, nc = E.contact_number(contact, pl, n)
    assert int(nr) == 1 and int(nc) == 2 * n - 4
    np.testing.assert_allclose(z, 2 * (2 * n - 4) / (n - 1), rtol=EXACT_REL)
    # shrinking 1, 2 and 6 leaves 7 with two contacts; removing it leaves 8 (which had
    # three) with two: the rattler search must iterate. Compare with a plain set algorithm.
    d = d.at[jnp.array([1, 2, 6])].set(0.5)
    pl = P.build(s, d, L, 0.0, 1.3, 512)
    contact = np.asarray(E.contact_mask(s, pl, L, 0.0))
    edges = list(zip(np.asarray(pl.i)[contact], np.asarray(pl.j)[contact]))
    want, changed = set(), True
    while changed:
        deg = np.zeros(n, int)
        for i, j in edges:
            if i not in want and j not in want:
                deg[i] += 1
                deg[j] += 1
        new = {p for p in range(n) if deg[p] < 3}
        changed = not new <= want
        want |= new
    assert {1, 2, 6, 7, 8} <= want
    got = np.flatnonzero(np.asarray(E.rattlers(jnp.asarray(contact), pl, n)))
    assert set(got.tolist()) == want


def test_batched_equals_per_sample():
    samples = [overlapped(n=32, seed=10 + b, gamma=g, phi=p)
               for b, (g, p) in enumerate([(0.0, 0.9), (0.3, 0.95), (-0.2, 0.85)])]
    gam = jnp.asarray([0.0, 0.3, -0.2])
    s = jnp.stack([x[0] for x in samples])
    L = jnp.asarray([x[2] for x in samples])
    pls = [x[3] for x in samples]
    pl = jax.tree.map(lambda *a: jnp.stack(a), *pls)
    n = s.shape[1]
    fns = {
        "energy": E.energy, "forces": E.forces, "shear_stress": E.shear_stress,
        "pressure": E.pressure, "born_modulus": E.born_modulus,
    }
    for name, fn in fns.items():
        fn = jax.jit(fn)
        batched = fn(s, pl, L, gam, 1.3)
        vm = jax.vmap(fn, in_axes=(0, 0, 0, 0, None))(s, pl, L, gam, 1.3)
        for b in range(3):
            one = fn(s[b], pls[b], L[b], gam[b], 1.3)
            np.testing.assert_allclose(batched[b], one, rtol=BATCHED_REL, atol=BATCHED_ABS, err_msg=name)
        np.testing.assert_allclose(batched, vm, rtol=BATCHED_REL, atol=BATCHED_ABS, err_msg=name)
    contact = E.contact_mask(s, pl, L, gam)
    zb = E.contact_number(contact, pl, n)
    for b in range(3):
        zo = E.contact_number(E.contact_mask(s[b], pls[b], L[b], gam[b]), pls[b], n)
        for x, y in zip(zb, zo):
            np.testing.assert_allclose(x[b], y)
    # two leading axes
    s4 = jnp.stack([s[:2], s[1:]])
    pl4 = jax.tree.map(lambda a: jnp.stack([a[:2], a[1:]]), pl)
    e4 = E.energy(s4, pl4, jnp.stack([L[:2], L[1:]]), jnp.stack([gam[:2], gam[1:]]))
    np.testing.assert_allclose(e4[1, 1], E.energy(s[2], pls[2], L[2], gam[2]), rtol=BATCHED_REL)


def test_jit_and_grad_compose():
    s, d, L, pl = overlapped(seed=12)
    f = jax.jit(E.forces)
    np.testing.assert_allclose(f(s, pl, L, 0.1), E.forces(s, pl, L, 0.1), rtol=FEW_OPS_REL)
    dk = jax.grad(E.energy, argnums=4)(s, pl, L, 0.1, 2.0)
    np.testing.assert_allclose(dk, E.energy(s, pl, L, 0.1, 1.0), rtol=ROUNDOFF_REL)  # U ∝ k


def test_fractional_velocity_inverts_box():
    rng = np.random.default_rng(13)
    f = jnp.asarray(rng.normal(size=(10, 2)))
    L, g, zeta = 7.0, 0.33, 2.0
    v = E.fractional_velocity(f, L, g, zeta)
    np.testing.assert_allclose(space.to_real(v, L, g), f / zeta, rtol=BATCHED_REL)
