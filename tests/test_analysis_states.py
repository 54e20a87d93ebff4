"""States from stroboscopic positions, period M, γ_c bracket, N_cc."""

import jax
import jax.numpy as jnp
import numpy as np

from jamshear.analysis import contacts, states
from tolerances import ROUNDOFF_REL


def strobe_base(rng, C=8, N=10):
    return np.repeat(rng.uniform(0, 10, size=(1, N, 2)), C + 1, axis=0)


def test_fixed_point_is_absorbing_period_one():
    st = strobe_base(np.random.default_rng(0))
    st = st + 1e-9 * np.random.default_rng(1).normal(size=st.shape)  # noise ≪ d_c
    dr, M, absorbing = states.state(states.displacements(st))
    assert bool(absorbing) and int(M) == 1 and float(dr) < 1e-8


def test_period_two_sequence():
    rng = np.random.default_rng(2)
    st = strobe_base(rng)
    jump = rng.normal(size=st.shape[1:]) * 0.05
    st[1::2] += jump  # alternates between two configurations
    dm = states.displacements(st, m_max=4)
    assert dm.shape == (8, 4)
    expect = np.mean(np.linalg.norm(jump, axis=-1))
    np.testing.assert_allclose(dm[-1], [expect, 0, expect, 0], atol=1e-14)
    dr, M, absorbing = states.state(dm)
    assert bool(absorbing) and int(M) == 2


def test_drifting_sequence_is_plastic():
    st = strobe_base(np.random.default_rng(3))
    st = st + 1e-3 * np.arange(9)[:, None, None] * np.array([1.0, 0.0])
    dm = states.displacements(st)
    dr, M, absorbing = states.state(dm)
    assert not bool(absorbing)
    np.testing.assert_allclose(dr, 1e-3, rtol=1e-10)
    assert int(M) == 1  # the smallest displacement is after one cycle
    np.testing.assert_allclose(states.dr_series(dm), 1e-3, rtol=1e-10)


def test_early_cycles_are_inf_and_batched():
    rng = np.random.default_rng(4)
    st = np.stack([strobe_base(rng, C=2) for _ in range(3)])  # (3, 3, N, 2)
    dm = states.displacements(st, m_max=4)
    assert dm.shape == (3, 2, 4)
    assert np.isinf(dm[:, 0, 1:]).all() and np.isinf(dm[:, 1, 2:]).all()
    assert np.isfinite(dm[:, 1, :2]).all()
    dr, M, ab = jax.jit(states.state)(dm)
    assert dr.shape == (3,) and bool(jnp.all(ab)) and bool(jnp.all(M == 1))


def test_yield_bracket():
    g = np.array([0.08, 0.01, 0.04, 0.02, 0.05])  # unsorted on purpose
    f = np.array([0.0, 1.0, 0.75, 1.0, 0.25])
    lo, hi = states.yield_bracket(g, f)
    assert float(lo) == 0.04 and float(hi) == 0.05
    lo, hi = states.yield_bracket(g, np.ones(5))  # never plastic: γ_c above the sweep
    assert float(lo) == 0.08 and np.isnan(hi)
    # mostly plastic from the smallest amplitude on (a re-entrant absorbing point above
    # does not make a bracket): γ_c below the sweep
    lo, hi = states.yield_bracket(g, np.array([0.0, 0.25, 0.5, 0.0, 0.0]))
    assert np.isnan(lo) and float(hi) == 0.01


def test_n_cc_and_toggle_counting():
    # a contact sequence per pair over a cycle: closed→open→closed is one cyclic event
    seq = np.array([[1, 1, 1, 1, 1],   # always in contact: 0
                    [1, 0, 0, 1, 1],   # opens and closes again: 1
                    [0, 1, 0, 1, 0],   # twice: 2
                    [0, 0, 1, 1, 1]],  # made for good: 0
                   bool).T
    t = jnp.zeros(4, jnp.int32)
    for k in range(1, seq.shape[0]):
        t = contacts.update_toggles(t, seq[k - 1], seq[k])
    np.testing.assert_array_equal(t, [0, 2, 4, 1])
    assert int(contacts.n_cc(t)) == 3
    np.testing.assert_array_equal(contacts.n_cc(jnp.stack([t, t * 0])), [3, 0])


def test_z_of_theta_reference_packing(reference_packing):
    from jamshear import pairs

    p = reference_packing
    s = jnp.asarray(p["positions"] / p["L"])
    pl = pairs.build(s, p["diameters"], p["L"], 0.0, 1.3, 2048)
    z = contacts.z_of_theta(jnp.stack([s, s]), pl, p["L"], jnp.array([0.0, 0.0]))
    np.testing.assert_allclose(z, p["ref"]["static"]["z_without_rattlers"], rtol=ROUNDOFF_REL)
    z_all = contacts.z_of_theta(s[None], pl, p["L"], jnp.zeros(1), remove_rattlers=False)
    np.testing.assert_allclose(z_all, 2 * p["ref"]["static"]["n_contacts"] / 256, rtol=ROUNDOFF_REL)
