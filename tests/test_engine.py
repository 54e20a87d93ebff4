"""The engine (jamshear.engine) and the named accumulators (jamshear.accumulate):
loop orders agree, the chunk equals a plain Python loop over the stepper's steps, and the
accumulators finalize an analytic stress signal to its moduli."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jamshear import accumulate as A
from jamshear import driver as DR
from jamshear import engine as EN
from jamshear import pairs as P
from jamshear import oscillatory as O
from jamshear import protocol as PR
from jamshear.dynamics.overdamped import ListParams, System, overdamped
from tolerances import (BATCHED_REL, DIFFERENCE_REL, EXACT_REL, FEW_OPS_REL, ROUNDOFF_REL,
                        SUM_ABS)

N, B, N_STEP, DT = 32, 3, 40, 0.05


@pytest.fixture(scope="module")
def batch():
    rng = np.random.default_rng(0)
    d = np.tile(np.r_[np.ones(N // 2), np.full(N // 2, 1 / 1.4)], (B, 1))
    L = np.sqrt(np.sum(np.pi * d**2 / 4, -1) / 0.85)
    d[0] *= 0.05  # sample 0 has no contacts, so its pair list is never rebuilt
    s = jnp.asarray(rng.uniform(0, 1, (B, N, 2)))
    system = System(jnp.asarray(L), jnp.asarray(d), jnp.asarray([0.01, 0.05, 0.1]),
                    jnp.ones(B), jnp.ones(B))
    lp = ListParams(1.0, 0.3, 512)
    cfg = O.make_config([0.01, 0.05, 0.1], 2 * np.pi / (N_STEP * DT), samples=B, dt=DT,
                        cycles=2, integrator="euler")  # the fixed-step chunk is under test
    return s, system, lp, cfg


def _chunk(batch, measure, order, nsteps=25):
    s, system, lp, cfg = batch
    state = overdamped(N_STEP, DT, lp).init(s, system)
    acc = A.init(B, N, lp.capacity, cfg.K)
    if measure:
        acc = A.start_measurement(acc, system.L[:, None, None] * s, jnp.zeros((B, 512), bool))
    chunk = EN.make_chunk(N_STEP, DT, lp, cfg, measure, None, order)
    return jax.device_get(chunk(state, acc, system, nsteps))


@pytest.mark.slow  # two chunk compilations per case (~30 s on the loaded 2-core machine)
@pytest.mark.parametrize("measure", [False, True])
def test_sample_and_step_orders_give_the_same_numbers(batch, measure):
    """Samples never interact, so advancing the batch step by step or each sample through
    the chunk in turn must agree (to the round-off of a different fusion)."""
    a, b = _chunk(batch, measure, "samples"), _chunk(batch, measure, "steps")
    assert bool(a[2]) and bool(b[2]) and not bool(a[3]) and not bool(b[3])
    # the rebuild branch (batching.cond) ran for samples 1 and 2 only, in both orders
    for out in (a, b):
        np.testing.assert_array_equal(np.asarray(out[0].pairs.gamma_ref) != 0,
                                      [False, True, True])
    for x, y in zip(jax.tree.leaves(a[:2]), jax.tree.leaves(b[:2])):
        np.testing.assert_allclose(np.asarray(x, float), np.asarray(y, float),
                                   rtol=ROUNDOFF_REL, atol=1e-15)


@pytest.mark.slow  # two chunk compilations (~30 s on the loaded 2-core machine)
def test_step_order_with_the_flat_pair_pass_equals_sample_order(batch, monkeypatch):
    """The engine's step order is a vmap of the one-sample stepper; off CPU its pair pass
    runs the batch as one flat system (batching.per_sample's rule). Forced here on CPU, it
    must give the sample order's numbers (each sample alone, no vmap)."""
    from jamshear import batching
    a = _chunk(batch, True, "samples")
    EN._jit_chunk.cache_clear()
    offsets = batching.offset_indices
    flat_calls = []
    monkeypatch.setattr(batching, "default_mode", lambda platform=None: "flat")
    monkeypatch.setattr(batching, "offset_indices",
                        lambda *a_: flat_calls.append(1) or offsets(*a_))
    try:
        b = _chunk(batch, True, "steps")
    finally:
        EN._jit_chunk.cache_clear()  # the flat program must not serve later tests
    assert flat_calls  # the flat pair pass was traced
    assert bool(a[2]) and bool(b[2])
    for x, y in zip(jax.tree.leaves(a[:2]), jax.tree.leaves(b[:2])):
        np.testing.assert_allclose(np.asarray(x, float), np.asarray(y, float),
                                   rtol=ROUNDOFF_REL, atol=1e-15)


@pytest.mark.slow  # a chunk and a step compilation (~25 s on the loaded 2-core machine)
def test_chunk_equals_a_python_loop_over_the_step(batch):
    """The jitted chunk's stress sums against a host loop over the bare ``step`` with
    numpy sums of σ(θ_n) sin kθ_n (θ_n from the integer step count, docs/model.md §4)."""
    s, system, lp, cfg = batch
    nsteps = 25
    out = _chunk(batch, False, "steps", nsteps)
    stepper = overdamped(N_STEP, DT, lp)
    step = jax.jit(stepper.step)  # one sample: the host loop runs the samples in turn
    k = np.arange(1, cfg.K + 1)
    want_sin = np.zeros((B, cfg.K))
    want_cos = np.zeros((B, cfg.K))
    want_s = []
    for b in range(B):
        sys_b = jax.tree.map(lambda x: x[b], system)
        state = stepper.init(s[b], sys_b)
        for n in range(nsteps):
            state, aux, _ = step(state, sys_b, ())
            theta = 2 * np.pi * (n % N_STEP) / N_STEP
            want_sin[b] += float(aux.sigma) * np.sin(k * theta)
            want_cos[b] += float(aux.sigma) * np.cos(k * theta)
        want_s.append(np.asarray(state.s))
    np.testing.assert_allclose(out[1].sum_sin, want_sin, rtol=ROUNDOFF_REL, atol=1e-17)
    np.testing.assert_allclose(out[1].sum_cos, want_cos, rtol=ROUNDOFF_REL, atol=1e-17)
    np.testing.assert_allclose(out[0].s, np.stack(want_s), rtol=BATCHED_REL, atol=1e-15)
    assert int(out[0].step) == nsteps


def test_named_accumulators_cover_the_state_in_order():
    fields = sum((a.fields for a in A.ACCUMULATORS), ())
    assert fields == A.Accumulators._fields
    one = A.init_one(N, 64, 3)
    many = A.init(4, N, 64, 3)
    for x, y in zip(one, many):
        assert y.shape == (4,) + x.shape and y.dtype == x.dtype and not np.any(y)


def test_stress_accumulator_finalizes_an_analytic_loop_to_its_moduli():
    """σ(θ) = γ0 (G' sin θ + G'' cos θ) + γ0 G'_3 sin 3θ on the n_step phases of one
    cycle: the rectangle rule is exact for these harmonics, so STRESS gives back G', G''
    and the third harmonic (Eqs. 4, 5), one sample or a batch alike."""
    g0, Gp, Gpp, G3, K = 0.02, 0.7, 0.05, 0.01, 4
    acc1 = A.init_one(N, 8, K)
    accb = A.init(2, N, 8, K)
    for n in range(N_STEP):
        th = PR.phase(n, N_STEP)
        sig = g0 * (Gp * jnp.sin(th) + Gpp * jnp.cos(th) + G3 * jnp.sin(3 * th))
        sk, ck = A.harmonic_weights(th, K)
        acc1 = A.STRESS.update(acc1, sig, sk, ck, jnp.zeros(3))
        accb = A.STRESS.update(accb, jnp.stack([sig, 2 * sig]), sk, ck, jnp.zeros((2, 3)))
    G, Gl = A.STRESS.finalize(acc1, g0, N_STEP)
    np.testing.assert_allclose(G, [Gp, 0, G3, 0], atol=SUM_ABS)
    np.testing.assert_allclose(Gl, [Gpp, 0, 0, 0], atol=SUM_ABS)
    Gb, _ = A.STRESS.finalize(accb, jnp.asarray([g0, g0]), N_STEP)
    np.testing.assert_allclose(Gb, [[Gp, 0, G3, 0], [2 * Gp, 0, 2 * G3, 0]], atol=SUM_ABS)


def test_strain_schedule_closes_every_cycle():
    """γ_n from the integer step count: exactly 0 at every cycle end, however long."""
    n = np.array([0, N_STEP, 7 * N_STEP, 10**9 * N_STEP])
    np.testing.assert_array_equal(np.asarray(PR.strain(n, N_STEP, 0.1)), 0.0)
    np.testing.assert_allclose(PR.strain(N_STEP // 4, N_STEP, 0.1), 0.1, rtol=EXACT_REL)
    np.testing.assert_allclose(PR.strain_increment(3, N_STEP, 0.1),
                               PR.strain(4, N_STEP, 0.1) - PR.strain(3, N_STEP, 0.1),
                               rtol=DIFFERENCE_REL)
    np.testing.assert_allclose(PR.strain(5, N_STEP, 0.1, half=True),
                               0.1 * np.sin(2 * np.pi * 5.5 / N_STEP), rtol=FEW_OPS_REL)


def test_chunk_boundaries_include_record_phases_and_the_cycle_end():
    ends = DR.boundaries(100, 30, True, 4)
    assert ends == [25, 30, 50, 60, 75, 90, 100]
    assert DR.boundaries(100, 30, False, 4) == [30, 60, 90, 100]
    assert DR.record_offsets(100, 4).tolist() == [0, 25, 50, 75]


def test_bad_loop_order_is_refused(batch):
    s, system, lp, cfg = batch
    from jamshear.checks import ParameterError

    with pytest.raises(ParameterError, match="order"):
        EN.make_chunk(N_STEP, DT, lp, cfg, False, None, "diagonal")


def test_equal_runs_share_one_compiled_chunk(batch):
    """A second chunk of the same schedule, list size and batch shape (a notebook cell run
    again, the next run of a sweep) is the same jitted program, called with new arrays
    without compiling again; another measure flag or order is another program."""
    s, system, lp, cfg = batch
    cfg2 = O.make_config([0.02, 0.05, 0.1], 2 * np.pi / (N_STEP * DT), samples=B, dt=DT,
                         cycles=2, integrator="euler")  # other γ0: per-sample arguments
    c1 = EN.make_chunk(N_STEP, DT, lp, cfg, False, None, "steps")
    c2 = EN.make_chunk(N_STEP, DT, lp, cfg2, False, None, "steps")
    assert c2 is c1
    assert EN.make_chunk(N_STEP, DT, lp, cfg, True, None, "steps") is not c1
    assert EN.make_chunk(N_STEP, DT, lp, cfg, False, None, "samples") is not c1
    for g0, shift in ((system.gamma0, 0.0), (system.gamma0 * 2, 0.1)):
        sys_ = system._replace(gamma0=g0)
        state = overdamped(N_STEP, DT, lp).init(jnp.mod(s + shift, 1.0), sys_)
        acc = A.init(B, N, lp.capacity, cfg.K)
        jax.block_until_ready(c1(state, acc, sys_, 7))
    assert c1._cache_size() == 1


@pytest.mark.parametrize("kind", [dict(integrator="rkc"), dict(integrator="euler"),
                                  dict(dynamics="underdamped")], ids=str)
def test_a_second_equal_run_compiles_nothing(packings_n32_file, kind):
    """A run repeated in one process (a notebook cell run again, the Euler run beside the
    RKC one that the benchmarks time) finds every program it needs compiled in memory: the
    chunk, the observer of the chunk ends (compiled anew in every run until session 18,
    ~2 s at N = 1000) and the small host-side functions. Counted with JAX's own events:
    compile requests to the persistent cache (on in the test session) and backend
    compiles (without one)."""
    import jamshear

    pk, _ = jamshear.read_packings(packings_n32_file)
    # an ω no other test runs (n_step = 243), so that the first run compiles here
    cfg = O.make_config(0.01, 0.517, samples=2, cycles=2, record_phases=8, **kind)
    # a program not in memory goes to the persistent cache (a request, then a hit or a
    # backend compile) or, without one, straight to a backend compile
    counts = {"/jax/compilation_cache/compile_requests_use_cache": 0,
              "/jax/core/compile/backend_compile_duration": 0}

    def listen(event, *args, **kw):
        if event in counts:
            counts[event] += 1

    jax.monitoring.register_event_listener(listen)
    jax.monitoring.register_event_duration_secs_listener(listen)
    try:
        first = O.run(pk, cfg, progress=False)
        n_first = dict(counts)
        second = O.run(pk, cfg, progress=False)
    finally:
        jax.monitoring.unregister_event_listener(listen)
        jax.monitoring.unregister_event_duration_listener(listen)
    assert sum(n_first.values()) > 0  # the listeners see the first run's compilations
    assert counts == n_first, f"the second run compiled: {counts} after {n_first}"
    np.testing.assert_array_equal(first.data["G_storage_n"], second.data["G_storage_n"])


def test_rkc_runs_at_another_frequency_and_tolerance_compile_neither_chunk_nor_init(
        packings_n32_file):
    """RKC's program takes the schedule (n_step, Δt_eff, atol) as data: a run at a second
    ω and atol in one process (a sweep over ω, the paper's two frequencies) reuses the
    chunk and ``init`` compiled for the first (3–5 s and 1–3 s cold at N = 256–1000).
    Read from JAX's compile log, which names each program that is traced and lowered
    anew (before session 20 both were compiled again for every ω and atol)."""
    import logging

    import jamshear

    pk, _ = jamshear.read_packings(packings_n32_file)
    names = []

    class Names(logging.Handler):
        def emit(self, record):
            msg = record.getMessage()
            if msg.startswith("Compiling "):
                names.append(msg.split()[1])

    handler = Names()
    logger = logging.getLogger("jax")
    logger.addHandler(handler)
    try:
        with jax.log_compiles():
            # ω that no other test runs (n_step = 252, 239)
            O.run(pk, O.make_config(0.01, 0.5006, samples=2, cycles=1, record_phases=8),
                  progress=False)
            n_first = list(names)
            second = O.run(pk, O.make_config(0.01, 0.5258, samples=2, cycles=1,
                                             record_phases=8, atol=1e-9), progress=False)
    finally:
        logger.removeHandler(handler)
    again = names[len(n_first):]
    # the log is seen: the recorded phases' values are keyed on n_step, so each new ω
    # compiles them (the others may be in memory already from another test of this
    # list size: they are the ones shared over ω)
    assert "jit(record_values)" in n_first and "jit(record_values)" in again, (n_first, again)
    # the programs shared over ω: the chunk, RKC's start (ρ) and the chunk-end observer,
    # which also builds the first lists (overdamped.measure_state); each is compiled in
    # the first run unless another test of this list size compiled it before
    shared = {"jit(chunk)", "jit(init_rho)", "jit(measure_state)"}
    assert not shared & set(again), again
    assert second.integrator_max_stages.max() > 1  # RKC steps (Euler: one stage)
    assert np.all(np.isfinite(second.data["G_storage_n"]))


@pytest.mark.parametrize("dynamics,integrator", [("overdamped", "euler"),
                                                 ("overdamped", "rkc"),
                                                 ("underdamped", None)])
def test_chunk_output_has_the_input_types(batch, dynamics, integrator):
    """A chunk's output state and accumulators are its next call's input: any leaf whose
    dtype, shape or weak type changes makes jit compile the chunk a second time in every
    run (RKC's step size was weakly typed at init until session 8: ~15–50 s more per
    run). Checked abstractly with jax.eval_shape, nothing compiled."""
    s, system, lp, _ = batch
    cfg = O.make_config([0.01, 0.05, 0.1], 2 * np.pi / (N_STEP * DT), samples=B, dt=DT,
                        cycles=2, dynamics=dynamics, integrator=integrator)
    state = EN.chunk_stepper(N_STEP, DT, lp, cfg).init(s, system)
    acc = A.init(B, N, lp.capacity, cfg.K)
    chunk = EN.make_chunk(N_STEP, DT, lp, cfg, False)
    out = jax.eval_shape(chunk, state, acc, system, 25)

    def avals(tree):
        return [(x.shape, x.dtype, bool(getattr(x, "weak_type", False)))
                for x in jax.tree.leaves(tree)]

    assert avals(out[:2]) == avals((state, acc)), (dynamics, integrator)


def test_gradients_pass_through_the_batched_step(batch):
    """Reverse mode through 25 batched Euler steps (the batch rules of the rebuild and
    the pair pass inside; samples 1 and 2 rebuild) equals forward mode, and both equal a
    central finite difference along a random direction."""
    s, system, lp, _ = batch
    stepper = overdamped(N_STEP, DT, lp)
    step = EN.batch_step(stepper)

    def f(s0):
        def body(_, carry):
            state, total = carry
            state, aux, _ = step(state, system)
            return state, total + jnp.sum(aux.sigma)

        state, total = jax.lax.fori_loop(0, 25, body, (stepper.init(s0, system), 0.0))
        return total + jnp.sum(state.s**2)

    v = jnp.asarray(np.random.default_rng(1).normal(size=s.shape))
    rev = float(jnp.sum(jax.jit(jax.grad(f))(s) * v))
    fwd = float(jax.jvp(f, (s,), (v,))[1])
    h = 1e-6  # central difference: O(h²) truncation, ~1e-10 round-off
    fd = float((f(s + h * v) - f(s - h * v)) / (2 * h))
    np.testing.assert_allclose(rev, fwd, rtol=ROUNDOFF_REL)
    np.testing.assert_allclose(rev, fd, rtol=1e-6)


def test_overdamped_observer_measures_what_the_next_euler_step_measures(batch):
    """The chunk-end observer of overdamped runs (:func:`engine.observe_overdamped`: the
    program that also builds the first lists, the schedule as data) against one Euler
    step's own measurement at the same state (the stepper's ``StepAux``, its stepped
    state discarded): σ, contacts, the list it steps with and the kinetic energy, bit for
    bit, at a strain off the cycle end and with one sample moved past the skin so that
    only it is rebuilt."""
    s, system, lp, cfg = batch
    stepper = overdamped(N_STEP, DT, lp)
    state = stepper.init(s, system)
    # 7 steps into the cycle (γ ≠ 0); sample 2's disks moved by 0.6 skin each, in random
    # directions (past the rebuild bound: 2 (1 + |γ|) u ≥ skin)
    u = np.random.default_rng(1).normal(size=(N, 2))
    u = 0.6 * lp.skin * u / np.linalg.norm(u, axis=1, keepdims=True)
    moved = state.s.at[2].add(u / system.L[2])
    state = state._replace(s=moved, step=jnp.asarray(7, jnp.int64))
    old = jax.device_get(EN._jit_observe(stepper)(state, system))
    new = jax.device_get(EN.make_observe(N_STEP, DT, lp, cfg)(state, system))
    need = np.asarray(jax.device_get(P.needs_rebuild(
        state.pairs, state.s, system.L, PR.strain(7, N_STEP, system.gamma0), lp.r_cut,
        lp.skin)))
    assert need.tolist() == [False, False, True]  # the case is the one described
    for a, b in zip(jax.tree.leaves(old[:3]), jax.tree.leaves(new[:3])):
        np.testing.assert_array_equal(a, b)
    # of the step's energy flow the observer's callers read the kinetic energy alone
    # (the step's work and dissipation belong to the step, not to the state)
    np.testing.assert_array_equal(old[3][:, 2], new[3][:, 2])
