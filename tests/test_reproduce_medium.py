"""jamshear reproduce --scale medium: its run list, integrators, cost estimate, and that
a reproduce killed in the middle resumes where it stopped (toy sizes)."""

import dataclasses
import os
import signal

import numpy as np
import pytest

from jamshear import reproduce as RP
from jamshear.checks import ParameterError
from jamshear.cli import main
from jamshear.reproduce import figures as RF
from jamshear.reproduce import recipes as RR


def test_medium_plans_the_issue_runs_on_rkc():
    r = RP.RECIPES["medium"]
    jobs = RP.plan(r)
    names = [j.name for j in jobs]
    assert len(set(names)) == len(names)
    om = {j.omega: j for j in jobs if "omega" in j.kinds and not j.packing_set}
    assert sorted(om) == [1e-5, 1e-4, 1e-3]
    for j in om.values():  # N = 1000, φ = 0.87, γ0 ∈ {1e-3, 1e-2, 2e-2}
        assert j.N == 1000 and sorted(j.groups) == [(0.87, 1e-3), (0.87, 0.01), (0.87, 0.02)]
    # 12 more packings at φ0 for the residual loss (γ0 = 0.01, 0.02), at every ω, each
    # in a file of its own: 16 samples per point there
    extra = {j.omega: j for j in jobs if j.packing_set == "extra"}
    assert sorted(extra) == sorted(om) and len(set(j.name for j in extra.values())) == 3
    for j in extra.values():
        assert j.kinds == ["omega"] and j.samples == 12 and j.cycles == om[j.omega].cycles
        assert sorted(j.groups) == [(0.87, 0.01), (0.87, 0.02)]
        assert j.key(r)["packing_set"] == "extra" and "packing_set" not in om[j.omega].key(r)
        idx = RR.packing_indices(j, r, r.samples)  # after the 4 φ × 4 main packings
        assert list(idx) == 2 * list(range(16, 28))
    # Figs. 2, 3(a) at ω = 1e-4 for the paper's four φ: the ω run holds the φ = 0.87
    # groups it shares with the sweep, the sweep's own part holds the rest, no group twice
    sweep = [j for j in jobs if "sweep" in j.kinds]
    assert {j.omega for j in sweep} == {1e-4} and om[1e-4] in sweep
    groups = [g for j in sweep for g in j.groups]
    assert len(groups) == len(set(groups))
    assert set(groups) >= {(p, g) for p in RP.PHIS for g in r.gamma0}
    assert {p for p, _ in groups} == set(RP.PHIS)
    for j in jobs:
        if j.dynamics == "overdamped":
            assert j.integrator == "rkc" and j.atol == 1e-8 and "_rkc" in j.name
            assert j.key(r)["integrator"] == "rkc"
    ud = [j for j in jobs if j.dynamics == "underdamped"]
    assert len(ud) == 1 and ud[0].N == 256 and (0.87, 1e-6) in ud[0].groups
    aqs = [j for j in jobs if j.dynamics == "aqs"]
    assert [j.aqs_steps for j in aqs] == [64, 128, 256] and len({j.name for j in aqs}) == 3
    assert not [j for j in jobs if "yield" in j.kinds]


def test_every_recipe_names_its_integrator_and_quick_stays_euler():
    for name, r in RP.RECIPES.items():
        assert r.integrator in ("euler", "rkc"), name
        RP.plan(r)
    with pytest.raises(ParameterError, match="integrator"):
        RP.plan(dataclasses.replace(RP.RECIPES["tiny"], integrator=None))
    # the quick scale's committed report (docs/figures/quick_report.md, "Runs") was made
    # with Euler under these names and keys: they must not change
    quick = RP.plan(RP.RECIPES["quick"])
    assert {j.name for j in quick} == {
        "overdamped_N256_w0.01_nc20_S4", "overdamped_N256_w0.01_nc10_S4",
        "overdamped_N256_w0.003_nc10_S4", "overdamped_N256_w0.001_nc10_S4",
        "overdamped_N1000_w0.01_nc100_S4", "underdamped_N256_w0.01_nc20_S4",
        "aqs_N256_nc10_S4"}
    for j in quick:
        assert "integrator" not in j.key(RP.RECIPES["quick"]) and j.integrator == "euler"


def test_rkc_cost_model_follows_the_measured_evaluation_counts():
    # the table's nodes are returned exactly; between and beyond them the count is
    # monotone in ω (fewer evaluations per cycle at higher ω)
    for w, ev in RR.RKC_EVALS_PER_CYCLE.items():
        assert RR.rkc_evals_per_cycle(w) == pytest.approx(ev, rel=1e-12)
    ws = np.logspace(-6, -2, 9)
    ev = [RR.rkc_evals_per_cycle(w) for w in ws]
    assert all(a > b for a, b in zip(ev, ev[1:]))
    r = RP.RECIPES["medium"]
    jobs = {j.omega: j for j in RP.plan(r) if "omega" in j.kinds and not j.packing_set}
    e4, e5 = (RP.estimate(jobs[w], r) for w in (1e-4, 1e-5))
    # same samples: the cost ratio is the ratio of evaluations per cycle × n_c
    ratio = (RR.rkc_evals_per_cycle(1e-5) * jobs[1e-5].cycles
             / (RR.rkc_evals_per_cycle(1e-4) * jobs[1e-4].cycles))
    rec = lambda j: 2 * r.record_phases * e4["samples"] * 1000 * RR.CPU_COST["record_particle"]  # noqa: E731
    assert (e5["cpu_seconds"] - rec(jobs[1e-5])) / (e4["cpu_seconds"] - rec(jobs[1e-4])) \
        == pytest.approx(ratio * e5["samples"] / e4["samples"], rel=1e-9)
    # an Euler run at ω = 1e-4 would need 1 256 638 evaluations per cycle and sample
    euler = dataclasses.replace(jobs[1e-4], integrator="euler", atol=None)
    assert RP.estimate(euler, r)["force_evaluations"] == e4["samples"] * 10 * 1256638


def test_medium_dry_run_prints_the_estimate_and_starts_nothing(tmp_path, capsys):
    out = tmp_path / "medium"
    assert main(["reproduce", "--scale", "medium", "--out", str(out), "--dry-run"]) == 0
    text = capsys.readouterr().out
    assert "estimated wall time" in text and "integrator rkc" in text
    assert "overdamped_N1000_w1e-05_nc" in text and "force evaluations" in text
    assert not out.exists()


def test_sign_reliable_after():
    G = np.array([[-1.0, 2, 3, 4], [1, -1, 1, 1], [1, 1, 1, 1]])
    assert RF.sign_reliable_after(G) == 3
    assert RF.sign_reliable_after(np.ones((2, 3))) == 1
    assert RF.sign_reliable_after(np.array([[1.0, -1]])) == 3


def _toy():
    """One φ, N = 16, RKC at one high ω (one compilation), AQS, underdamped: a few
    seconds of dynamics per job (the time goes into compiling)."""
    return RP.Recipe("toy", 16, 2, 0.5, (0.01,), 3, (0.5,), (1e-7, 0.01), 3, 0, 0, 0, (),
                     phis=(0.87,), record_phases=8, aqs_steps=(16,), aqs_cycles=1,
                     aqs_gamma0=(0.01,), underdamped_phis=(0.87,), underdamped_gamma0=(1e-6,),
                     underdamped_cycles=2, integrator="rkc", atol=1e-8)


@pytest.mark.slow
def test_killed_reproduce_resumes_where_it_stopped(tmp_path, monkeypatch):
    """A reproduce stopped by SIGTERM inside the RKC run, after a cheaper run has
    finished, keeps the finished run's file, resumes the RKC one from its checkpoint, and
    ends with the numbers of a run that was never stopped (RKC repeats the same
    operations after a resume)."""
    from jamshear.oscillatory import Interrupted
    from jamshear.result import read_run

    r = _toy()
    out = tmp_path / "toy"
    figs = ["fig3b_residual", "figS_underdamped"]
    jobs = RR.needed_jobs(RP.plan(r), figs, r, out)  # in the order they run: cheapest first
    second = [j for j in jobs if j.dynamics == "overdamped"][0]
    assert jobs.index(second) >= 1
    first = jobs[jobs.index(second) - 1]  # finished before the RKC run starts
    orig = RR._Progress.cycle_end
    killed = []

    def cycle_end(self, cycle, info):
        orig(self, cycle, info)
        if self.job.name == second.name and cycle == 1 and not killed:
            killed.append(cycle)
            os.kill(os.getpid(), signal.SIGTERM)  # what a killed reproduce receives

    monkeypatch.setattr(RR._Progress, "cycle_end", cycle_end)
    with pytest.raises(Interrupted):
        RP.reproduce(recipe=r, out=out, figures=figs, log=lambda *a: None)
    runs = out / "runs"
    assert (runs / f"{first.name}.h5").exists() and not (runs / f"{first.name}.ckpt").exists()
    assert (runs / f"{second.name}.ckpt").exists() and not (runs / f"{second.name}.h5").exists()
    assert float((runs / f"{second.name}.wall").read_text()) > 0
    mtime = (runs / f"{first.name}.h5").stat().st_mtime
    lines = []
    res = RP.reproduce(recipe=r, out=out, figures=figs, log=lines.append)
    assert any(f"resuming {second.name}" in str(x) for x in lines)
    assert (runs / f"{first.name}.h5").stat().st_mtime == mtime
    assert not list(runs.glob("*.ckpt")) and not list(runs.glob("*.wall"))
    assert "fig3b_residual" in res["figures"]
    resumed = read_run(runs / f"{second.name}.h5")
    # the same job never interrupted, in another directory
    pk, _ = RR.packings_for(r, 16, 2, out, log=lambda *a: None)
    RR.run_job(second, r, pk, 2, tmp_path / "fresh", log=lambda *a: None)
    fresh = read_run(tmp_path / "fresh" / "runs" / f"{second.name}.h5")
    np.testing.assert_array_equal(resumed.G_loss, fresh.G_loss)
    np.testing.assert_array_equal(resumed.strobe_positions, fresh.strobe_positions)
    assert resumed.attrs["integrator"] == "rkc"


@pytest.mark.slow
def test_toy_residual_loss_tables_and_energy_balance(tmp_path):
    """Fig. 3(b)'s excess is G'' − G''_lin per packing; at γ0 → 0 it must vanish against
    the exact linear response (an independent calculation), and the underdamped energy
    balance W = D + ΔU + ΔK must close (docs/underdamped.md: O(Δt²))."""
    from jamshear.reproduce.pipeline import _ensure

    r = _toy()
    out = tmp_path / "toy"
    res = RP.reproduce(recipe=r, out=out, figures=["fig3b_residual", "figS_energy_balance"],
                       log=lambda *a: None)
    assert set(res["figures"]) == {"fig3b_residual", "figS_energy_balance"}
    jobs = [j for j in RP.plan(r) if RR.cached(j, r, out)]
    ctx, _ = _ensure(r, out, jobs, jobs, [], lambda *a: None)
    rows, aqs = RF.residual_loss(ctx)
    small = [x for x in rows if x["gamma0"] == 1e-7]
    assert len(small) == 1
    for x in small:  # the last of 3 cycles from rest at ω = 0.5 vs the exact steady LR
        assert abs(x["ex"]) < 0.05 * x["lin"]
    assert [a["M"] for a in aqs] == [16]
    eb = RF.energy_balance(ctx.run("underdamped"))
    # leapfrog closes the balance to O(Δt²): docs/underdamped.md measured 5.7e-4 of W at
    # ω = 0.1; at this toy's ω = 0.5 from rest it is 2.2e-3 (measured), so 5e-3
    np.testing.assert_array_less(np.abs(eb["closure"]), 5e-3 * np.abs(eb["W"]))
    report = (out / "report.md").read_text()
    assert "Verdict" in report and "sign reliable" in report


@pytest.mark.slow
def test_separate_sweep_part_is_joined_for_the_figures(tmp_path):
    """medium's sweep lives in several files (the ω run's φ0 groups, one part per φ): the figures
    see one run holding every group once, with each file's numbers unchanged."""
    from jamshear.reproduce.pipeline import _ensure
    from jamshear.result import read_run

    r = dataclasses.replace(_toy(), gamma0=(0.01, 0.02), separate_sweep=True,
                            phis=(0.87, 0.86))
    jobs = RP.plan(r)
    parts = [j for j in jobs if "sweep" in j.kinds]
    assert {j.part for j in parts} == {""} | {f"sweep_phi{p:g}" for p in r.phis}
    out = tmp_path / "toy"
    res = RP.reproduce(recipe=r, out=out, figures=["fig2_storage", "fig3_loss"],
                       log=lambda *a: None)
    assert {"fig2_storage", "fig3_loss"} <= set(res["figures"])
    done = [j for j in jobs if RR.cached(j, r, out)]
    ctx, _ = _ensure(r, out, jobs, done, [], lambda *a: None)
    run = ctx.run("sweep")
    assert sorted(run.job.groups) == sorted({g for j in parts for g in j.groups})
    for j in parts:
        one = read_run(out / "runs" / f"{j.name}.h5")
        for phi, g in j.groups:
            idx = run.idx(phi, g)
            sel = np.flatnonzero(np.isclose(one.gamma0, g))
            np.testing.assert_array_equal(run.data["G_loss"][idx], one.G_loss[sel])
    # Fig. 3(a)'s excess over the linear response pairs each absorbing sample with the
    # exact G''_lin of its own packing (docs/model.md §10): here the packing is found by
    # its positions (the sample's first stroboscopic frame), not by index arithmetic,
    # and G''_lin comes from the linear-response code directly
    from jamshear.analysis.linear import linear_response, summary
    from jamshear.io import read_packings

    pk, _ = read_packings(out / f"packings_N{r.N}.h5")
    lin, ex, ex_se = RF._excess_over_linear(ctx, list(r.phis), list(r.gamma0))
    checked = 0
    for a, phi in enumerate(r.phis):
        for b, g in enumerate(r.gamma0):
            idx = run.idx(phi, g)
            keep = np.asarray(run.data["absorbing"][idx]).astype(bool)
            if not keep.any():
                assert np.isnan(ex[a, b])
                continue
            own = []
            for i in np.asarray(idx)[keep]:
                start = np.asarray(run.data["strobe_positions"][i, 0])
                dev = [np.max(np.abs(start - np.asarray(x))) for x in pk.positions]
                j = int(np.argmin(dev))
                assert dev[j] < 1e-9 and np.isclose(pk.phi[j], phi)
                lr = linear_response(pk.positions[j], pk.diameters[j], pk.box_size[j])
                own.append(summary(lr, [r.omega])["G_loss"][0])
            want = np.asarray(run.data["G_loss"][idx])[keep] - np.asarray(own)
            assert ex[a, b] == pytest.approx(want.mean(), rel=1e-9, abs=1e-15)
            assert lin[a, b] == pytest.approx(np.mean(own), rel=1e-9)
            checked += 1
    assert checked  # at least one (φ, γ0) group has absorbing samples
    report = (out / "report.md").read_text()
    assert "G'' − G''_lin ± SE" in report and "at M = 16" in report


@pytest.mark.slow
def test_extra_phi0_packings_join_the_frequency_sweep(tmp_path):
    """omega_extra_samples: packings of their own (a file apart, another seed) run in a
    job of their own at φ0; Fig. 3(b) sees the ω run and its extra part as one sample set,
    each sample paired with the exact G''_lin of its own packing, found here by its
    positions among both packing files (docs/model.md §10)."""
    from jamshear.analysis.linear import linear_response, summary
    from jamshear.io import read_packings
    from jamshear.reproduce.pipeline import _ensure

    r = dataclasses.replace(_toy(), phis=(0.87, 0.86), omega_extra_samples=2,
                            omega_extra_gamma0=(0.01,))
    out = tmp_path / "toy"
    res = RP.reproduce(recipe=r, out=out, figures=["fig3b_residual"], log=lambda *a: None)
    assert "fig3b_residual" in res["figures"]
    jobs = RP.plan(r)
    extra = [j for j in jobs if j.packing_set == "extra"]
    assert len(extra) == 1 and RR.cached(extra[0], r, out)
    main_pk, _ = read_packings(out / f"packings_N{r.N}.h5")
    extra_pk, _ = read_packings(out / f"packings_N{r.N}_extra.h5")
    assert extra_pk.n_samples == 2 and np.allclose(extra_pk.phi, 0.87)
    assert not np.allclose(extra_pk.positions, main_pk.positions[:2])  # other packings
    ctx, _ = _ensure(r, out, jobs, [j for j in jobs if RR.cached(j, r, out)], [],
                     lambda *a: None)
    (om,) = ctx.omega_runs()
    assert om.idx(0.87, 0.01).size == 4 and om.idx(0.87, 1e-7).size == 2
    rows, _ = RF.residual_loss(ctx)
    row = next(x for x in rows if x["gamma0"] == 0.01)
    assert row["n"] == 4
    every = list(main_pk.positions) + list(extra_pk.positions)
    dia = list(main_pk.diameters) + list(extra_pk.diameters)
    box = list(main_pk.box_size) + list(extra_pk.box_size)
    lin, found = [], set()
    for i in om.idx(0.87, 0.01):
        start = np.asarray(om.data["strobe_positions"][i, 0])
        dev = [np.max(np.abs(start - np.asarray(x))) for x in every]
        j = int(np.argmin(dev))
        assert dev[j] < 1e-9
        found.add(j)
        lin.append(summary(linear_response(every[j], dia[j], box[j]), [r.omega])["G_loss"][0])
    assert len(found) == 4 and {4, 5} <= found  # two main packings at φ0, both extras
    G = np.asarray(om.data["G_loss"])[om.idx(0.87, 0.01)]
    assert row["lin"] == pytest.approx(np.mean(lin), rel=1e-9)
    assert row["ex"] == pytest.approx(np.mean(G - np.asarray(lin)), rel=1e-9, abs=1e-15)
    # an ω whose extra part is unfinished is left out whole by --cached-only (its main
    # part alone holds other packings than the other ω's), not drawn from half its samples
    (out / "runs" / f"{extra[0].name}.h5").unlink()
    lines = []
    res = RP.reproduce(recipe=r, out=out, figures=["fig3b_residual"], cached_only=True,
                       log=lines.append)
    assert "fig3b_residual" in res["skipped"]
    assert any("left out" in str(x) for x in lines)


def test_residual_verdict_tells_zero_plateau_and_falling_apart():
    """The verdict's three readings from synthetic rows: an excess within 2 SE of zero at
    both ω is no residual loss; equal non-zero excesses are a plateau; excesses many
    combined SE apart have not levelled off."""
    def row(g, w, ex, se, G=1e-3):
        return dict(gamma0=g, omega=w, n=4, G=G, ex=ex, ex_se=se)

    rows = [row(1e-3, 1e-5, 1e-5, 1e-5), row(1e-3, 1e-4, -2e-5, 3e-5),
            row(1e-2, 1e-5, 5e-3, 1e-3), row(1e-2, 1e-4, 4e-3, 1e-3),
            row(2e-2, 1e-5, 1e-3, 2e-4), row(2e-2, 1e-4, 9e-3, 1e-3)]
    v = RF.residual_verdict(rows, [])
    assert "consistent with zero at both ω" in v[0]
    assert "consistent with a plateau" in v[1] and "zero" not in v[1]
    assert "not levelled off" in v[2]
    assert "at most" in v[1] and "at most" not in v[0] + v[2]
    # the same packings at both ω: their common scatter cancels in the paired change,
    # so equal means of widely scattered samples with a steady per-packing drop are a
    # change, not a plateau
    base = np.array([1e-3, 5e-3, 9e-3, 3e-3])
    lo = dict(row(1e-2, 1e-5, base.mean(), base.std(ddof=1) / 2),
              packings=np.arange(4), ex_samples=base)
    hi_s = base + np.array([1.0e-3, 1.1e-3, 0.9e-3, 1.0e-3])
    nx = dict(row(1e-2, 1e-4, hi_s.mean(), hi_s.std(ddof=1) / 2),
              packings=np.arange(4), ex_samples=hi_s)
    assert RF.paired_change(lo, nx) == pytest.approx(
        (-1e-3, np.std([0, -1e-4, 1e-4, 0], ddof=1) / 2, 4))
    (vp,) = RF.residual_verdict([lo, nx], [])
    assert "paired over 4 packings" in vp and "not levelled off" in vp
    # G'' falling exactly as ω^0.4 over the decade, per packing: the test finds it 0 SE away
    Gn = np.array([2e-3, 6e-3, 9e-3, 4e-3])
    Gl = Gn * 10 ** -0.4 * (1 + np.array([1e-3, -1e-3, 2e-3, -2e-3]))
    lo2, nx2 = (dict(x, G_samples=g) for x, g in ((lo, Gl), (nx, Gn)))
    (v4,) = RF.residual_verdict([lo2, nx2], [])
    z = float(v4.split("ω^0.4 continued from ω = 0.0001 is ")[1].split(" SE")[0])
    assert abs(z) < 1.0, v4
    (vc,) = RF.residual_verdict([{k: v for k, v in x.items() if k not in ("packings",)}
                                 for x in (lo, nx)], [])
    assert "combined SE" in vc and "consistent with a plateau" in vc
