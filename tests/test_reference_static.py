"""Static quantities of the independent reference packing (tests/data/reference/, computed
by codes that are not jamshear) against jamshear's energy module.

Tolerance: REFERENCE_STATIC_REL — the same formulae in float64 on the same positions, so
only round-off (sums of ~600 terms of O(1e-2)) separates the two codes. Counts are exact.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jamshear import energy as E
from jamshear import pairs as P
from jamshear.packing import packing_fraction, packing_stats
from tolerances import EXACT_REL, REFERENCE_STATIC_REL


@pytest.fixture(scope="module")
def system(reference_packing):
    rp = reference_packing
    L = rp["L"]
    s = jnp.asarray(rp["positions"] / L)
    d = jnp.asarray(rp["diameters"])
    pl = P.build(s, d, L, 0.0, float(d.max()) + 0.3, 2048)
    assert not bool(pl.overflow)
    return s, d, L, pl, rp["ref"]["static"]


def test_box_and_equilibrium(system, reference_packing):
    s, d, L, pl, ref = system
    np.testing.assert_allclose(L, ref["L"], rtol=EXACT_REL)
    np.testing.assert_allclose(packing_fraction(np.asarray(d), L), 0.87, rtol=1e-6)
    assert float(jnp.max(jnp.abs(E.forces(s, pl, L, 0.0)))) < 1e-12


def test_shear_stress_at_zero_strain(system):
    s, d, L, pl, ref = system
    np.testing.assert_allclose(E.shear_stress(s, pl, L, 0.0), ref["sigma_at_gamma0"],
                               rtol=REFERENCE_STATIC_REL)
    # and as the strain derivative of the energy (the reference's definition of σ)
    dudg = jax.grad(E.energy, argnums=3)(s, pl, L, jnp.asarray(0.0))
    np.testing.assert_allclose(dudg / L**2, ref["sigma_at_gamma0"], rtol=REFERENCE_STATIC_REL)


def test_contacts_and_rattlers(system):
    s, d, L, pl, ref = system
    n = s.shape[0]
    contact = E.contact_mask(s, pl, L, 0.0)
    z, n_r, n_c = E.contact_number(contact, pl, n)
    assert int(n_c) == ref["n_contacts"]
    assert int(n_r) == ref["n_rattlers_z_lt_3"]
    np.testing.assert_allclose(z, ref["z_without_rattlers"], rtol=EXACT_REL)


def test_affine_modulus(system):
    s, d, L, pl, ref = system
    np.testing.assert_allclose(E.born_modulus(s, pl, L, 0.0), ref["G_aff"],
                               rtol=REFERENCE_STATIC_REL)


def test_packing_stats_agree(reference_packing):
    """The host-side summary used by ``jamshear prepare`` gives the same numbers."""
    rp, ref = reference_packing, reference_packing["ref"]["static"]
    st = packing_stats(rp["positions"][None], rp["diameters"][None], np.array([rp["L"]]))
    np.testing.assert_allclose(st.sigma[0], ref["sigma_at_gamma0"], rtol=REFERENCE_STATIC_REL)
    assert int(st.n_contacts[0]) == ref["n_contacts"]
    assert int(st.n_rattlers[0]) == ref["n_rattlers_z_lt_3"]
    np.testing.assert_allclose(st.z[0], ref["z_without_rattlers"], rtol=EXACT_REL)
