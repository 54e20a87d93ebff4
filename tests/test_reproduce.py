"""jamshear reproduce: planning, caching and the tiny scale end to end."""

import time

import h5py
import numpy as np
import pytest

from jamshear import reproduce as RP
from jamshear.checks import ParameterError
from jamshear.cli import main


def tiny_dir(tmp_path_factory):
    """One tiny reproduction per pytest session (shared with test_notebooks)."""
    d = tmp_path_factory.getbasetemp() / "reproduce-tiny"
    if not (d / "report.md").exists():
        t0 = time.time()
        assert main(["reproduce", "--scale", "tiny", "--out", str(d)]) == 0
        (d / "first_seconds").write_text(str(time.time() - t0))
    return d


def test_plan_merges_same_batches():
    jobs = RP.plan(RP.RECIPES["tiny"])
    main_job = [j for j in jobs if "sweep" in j.kinds][0]
    # tiny: the ω = 0.05 frequency point and the yield runs share the sweep's batch
    assert {"sweep", "omega", "yield"} <= set(main_job.kinds)
    assert (0.87, 1e-7) in main_job.groups
    assert len({(p, g) for p, g in main_job.groups}) == len(main_job.groups)
    quick = RP.plan(RP.RECIPES["quick"])
    y = [j for j in quick if "yield" in j.kinds][0]
    assert y.N == 1000 and y.cycles == 100 and "sweep" not in y.kinds
    names = [j.name for j in quick]
    assert len(set(names)) == len(names)


def test_estimate_counts_particle_steps():
    import dataclasses

    # Euler: one force evaluation per particle and step (the paper scale itself runs RKC,
    # whose particle-steps are particle force evaluations: tests/test_reproduce_medium.py)
    r = dataclasses.replace(RP.RECIPES["paper"], integrator="euler")
    j = [j for j in RP.plan(r) if "sweep" in j.kinds][0]
    e = RP.estimate(j, r)
    # ω = 1e-4, Δt = 0.05: ceil(2π/5e-6) = 1256638 steps per cycle (docs/model.md §4)
    assert e["steps"] == 20 * 1256638
    assert e["particle_steps"] == e["samples"] * 1000 * e["steps"]


def test_paper_scale_only_prints_the_estimate(tmp_path, capsys):
    out = tmp_path / "paper"
    assert main(["reproduce", "--scale", "paper", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "estimated wall time" in text and "--yes" in text
    assert not out.exists()


def test_figure_selection():
    assert RP.resolve_figures("fig2,figS_ncc") == ["fig2_storage", "figS_ncc"]
    assert RP.resolve_figures(None) == list(RP.FIGURES)
    with pytest.raises(ParameterError, match="fig9"):
        RP.resolve_figures("fig9")
    # fig2 alone at quick scale does not start the (N = 1000, n_c = 100) yield runs
    jobs = RP.plan(RP.RECIPES["quick"])
    need = RP.needed_jobs(jobs, ["fig2_storage"])
    assert all("yield" not in j.kinds for j in need)


@pytest.mark.slow
def test_tiny_writes_every_figure_and_reuses_runs(tmp_path_factory, capsys):
    d = tiny_dir(tmp_path_factory)
    first = float((d / "first_seconds").read_text()) if (d / "first_seconds").exists() else None
    expected = list(RP.FIGURES)
    for f in expected:
        assert (d / f"{f}.png").stat().st_size > 5000, f
    report = (d / "report.md").read_text()
    for f in expected:
        assert f"## {f}" in report
    assert "φ_J = 0.8410" in report and "| N | 64 |" in report
    runs = sorted((d / "runs").glob("*.h5"))
    mtimes = {p: p.stat().st_mtime for p in runs}
    capsys.readouterr()
    t0 = time.time()
    res = RP.reproduce("tiny", d, log=lambda *a: None)
    second = time.time() - t0
    assert res["new_runs"] == 0
    assert {p: p.stat().st_mtime for p in sorted((d / "runs").glob("*.h5"))} == mtimes
    if first is not None:
        assert second < 0.7 * first
    assert not list((d / "runs").glob("*.ckpt"))


@pytest.mark.slow
def test_tiny_kelvin_voigt_matches_linear_response(tmp_path_factory):
    """At γ0 = 1e-7 the runs must match the exact linear response of the same packings
    over the measured cycle started from rest (docs/model.md §10, an independent calculation)."""
    from jamshear.analysis import linear
    from jamshear.io import read_packings

    d = tiny_dir(tmp_path_factory)
    r = RP.RECIPES["tiny"]
    pk, _ = read_packings(d / "packings_N64.h5")
    k = list(r.phis).index(0.87)
    pk = pk.select(np.arange(k * r.samples, (k + 1) * r.samples))
    for path in sorted((d / "runs").glob("overdamped_*.h5")):
        with h5py.File(path) as f:
            w, nc = float(f.attrs["omega"]), int(f.attrs["cycles"])
            sel = np.isclose(f["gamma0"][()], 1e-7)
            if not sel.any():
                continue
            Gs, Gl = f["G_storage"][()][sel], f["G_loss"][()][sel]
        rows = linear.packings_summary(pk, [w], cycle=nc)
        ref_s = np.array([x["G_storage_from_rest"][0] for x in rows])
        ref_l = np.array([x["G_loss_from_rest"][0] for x in rows])
        # Euler at Δt = 0.05 differs from the continuous response by O(ω Δt)
        np.testing.assert_allclose(Gs, ref_s, rtol=0.02)
        np.testing.assert_allclose(Gl, ref_l, rtol=0.03)


def test_cache_key_detects_changed_parameters(tmp_path):
    """A run file is reused only when its stored key matches the job exactly."""
    import dataclasses
    import json

    from jamshear.io import write_h5

    r = RP.RECIPES["tiny"]
    job = RP.plan(r)[0]
    path = tmp_path / "runs" / f"{job.name}.h5"
    write_h5(path, {"gamma0": np.zeros(1)}, {"reproduce_key": json.dumps(job.key(r))}, kind="run")
    assert RP.cached(job, r, tmp_path)
    assert not RP.cached(job, dataclasses.replace(r, record_phases=r.record_phases + 1), tmp_path)
    changed = dataclasses.replace(job, groups=job.groups[:-1])
    assert not RP.cached(changed, r, tmp_path)
    path.write_bytes(b"not hdf5")
    assert not RP.cached(job, r, tmp_path)
