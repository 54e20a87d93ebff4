"""`jamshear analyze` on synthetic run files written with jamshear.io.write_h5."""

import csv
import io
import json

import h5py
import numpy as np
import pytest

from jamshear import cli, energy
from jamshear.io import write_h5


def synthetic_run(path, packing, gamma0, omega, plastic, seed):
    rng = np.random.default_rng(seed)
    R = packing["positions"]
    S, N, K, C = len(gamma0), R.shape[0], 3, 4
    strobe = np.repeat(R[None, None], C + 1, axis=1).repeat(S, axis=0)
    for s, p in enumerate(plastic):
        if p:  # drift 1e-3 d0 per cycle
            strobe[s] += 1e-3 * np.arange(C + 1)[:, None, None] * np.array([1.0, 0.0])
    P = 8
    d = {
        "G_storage": rng.uniform(0.05, 0.07, S), "G_loss": rng.uniform(0.01, 0.02, S),
        "G_storage_n": rng.normal(size=(S, K)) * 1e-3, "G_loss_n": rng.normal(size=(S, K)) * 1e-3,
        "strobe_positions": strobe, "fourier/R": np.repeat(R[None], S, 0),
        "fourier/a": rng.normal(size=(S, K, N, 2)) * 1e-4,
        "fourier/b": rng.normal(size=(S, K, N, 2)) * 1e-4,
        "N_cc": rng.integers(0, 20, S), "diameters": np.repeat(packing["diameters"][None], S, 0),
        "box_size": np.full(S, packing["L"]), "phi": np.full(S, 0.87),
        "gamma0": np.asarray(gamma0, float),
        "pair_i": np.tile(np.arange(P), (S, 1)), "pair_j": np.tile(np.arange(P) + 1, (S, 1)),
        "contact_toggles": rng.integers(0, 3, (S, P)),
    }
    d["G_storage_n"][:, 0] = d["G_storage"]
    d["G_loss_n"][:, 0] = d["G_loss"]
    attrs = {"omega": omega, "dt": 0.05, "dt_eff": 0.05, "steps_per_cycle": 100, "cycles": C,
             "K": K, "dynamics": "overdamped"}
    write_h5(path, d, attrs, kind="run")
    return d


@pytest.fixture
def runs(tmp_path, reference_packing):
    """Two run files of 3 samples each (one shape: `jamshear analyze` compiles its programs
    for the first and reuses them for the second)."""
    a = synthetic_run(tmp_path / "a.h5", reference_packing, [0.01, 0.01, 0.02], 1e-2,
                      [False, False, True], 0)
    b = synthetic_run(tmp_path / "b.h5", reference_packing, [0.01, 0.02, 0.02], 1e-2,
                      [False, True, True], 1)
    return tmp_path, a, b


def test_analyze_merges_groups_and_writes_next_to_the_input(runs, capsys, reference_packing):
    tmp, a, b = runs
    before = (tmp / "a.h5").read_bytes()
    assert cli.main(["analyze", str(tmp / "a.h5"), str(tmp / "b.h5"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    g = {r["gamma0"]: r for r in out["groups"]}
    assert set(g) == {0.01, 0.02} and g[0.01]["samples"] == 3 and g[0.02]["samples"] == 3
    gs = np.array([a["G_storage"][0], a["G_storage"][1], b["G_storage"][0]])
    assert abs(g[0.01]["G_storage"] - gs.mean()) < 1e-14
    assert abs(g[0.01]["G_storage_se"] - gs.std(ddof=1) / np.sqrt(3)) < 1e-14
    assert g[0.01]["fraction_absorbing"] == 1.0 and g[0.02]["fraction_absorbing"] == 0.0
    assert out["yield"] == [{"phi": 0.87, "omega": 0.01, "gamma_c_lo": 0.01, "gamma_c_hi": 0.02,
                             "text": "0.01 < gamma_c < 0.02"}]
    assert (tmp / "a.h5").read_bytes() == before  # the input is never modified by default
    with h5py.File(tmp / "a.analysis.h5") as f:
        assert f.attrs["kind"] == "analysis" and f.attrs["source"] == str(tmp / "a.h5")
        for name, ds in f.items():
            if isinstance(ds, h5py.Dataset):
                assert ds.attrs["units"], name
        np.testing.assert_array_equal(f["absorbing"][()], [True, True, False])
        np.testing.assert_array_equal(f["period"][()], [1, 1, 1])
        # affine part equals the Born modulus of the centres (independent formula)
        from jamshear import pairs

        p = reference_packing
        pl = pairs.build(p["positions"] / p["L"], p["diameters"], p["L"], 0.0, 1.0, 1024)
        born = float(energy.born_modulus(p["positions"] / p["L"], pl, p["L"], 0.0))
        np.testing.assert_allclose(f["G_T1"][()] + f["G_T2"][()], born,
                                   rtol=1e-10)
        tot = f["G_T"][()]
        split = f["changing/G_T"][()] + f["persistent/G_T"][()]
        np.testing.assert_allclose(split, tot, rtol=1e-12)
        assert f["a_magnitude"].shape == (3, 3)
        assert f.attrs["d_c"] == 1e-4


def test_csv_table_rerun_in_place_and_no_write(runs, capsys):
    tmp, a, b = runs
    assert cli.main(["analyze", str(tmp / "a.h5"), "--csv", "--no-write"]) == 0
    rows = list(csv.DictReader(io.StringIO(capsys.readouterr().out)))
    assert len(rows) == 2 and rows[0]["gamma0"] == "0.01"
    assert not (tmp / "a.analysis.h5").exists()
    # --in-place: the analysis/ group of the run file, replaced by a rerun with another d_c
    assert cli.main(["analyze", str(tmp / "a.h5"), "--in-place"]) == 0
    assert cli.main(["analyze", str(tmp / "a.h5"), "--d-c", "1e-2", "--in-place"]) == 0
    text = capsys.readouterr().out
    assert "G'_T" in text and "[k]" in text and "legend:" in text
    with h5py.File(tmp / "a.h5") as f:
        assert bool(np.all(f["analysis/absorbing"][()]))
        assert f["analysis"].attrs["d_c"] == 1e-2
        np.testing.assert_array_equal(f["G_storage"][()], a["G_storage"])  # untouched
    # --out names the analysis file
    assert cli.main(["analyze", str(tmp / "b.h5"), "--out", str(tmp / "b_res.h5")]) == 0
    assert (tmp / "b_res.h5").exists() and not (tmp / "b.analysis.h5").exists()
    with h5py.File(tmp / "b.h5") as f:
        assert "analysis" not in f


def test_yield_bracket_is_one_sided_or_none_never_nan(runs, capsys):
    """All amplitudes absorbing: γ_c lies above the sweep (one-sided), printed as such."""
    tmp, a, b = runs
    assert cli.main(["analyze", str(tmp / "a.h5"), "--d-c", "1", "--no-write"]) == 0
    text = capsys.readouterr().out
    assert "gamma_c > 0.02" in text and "nan" not in text.split("legend:")[0]


def test_library_call_equals_the_cli(runs, capsys):
    """`jamshear analyze` prints exactly jamshear.analyze(...).table()."""
    import jamshear

    tmp, a, b = runs
    res = jamshear.analyze([tmp / "a.h5", tmp / "b.h5"])
    assert cli.main(["analyze", str(tmp / "a.h5"), str(tmp / "b.h5"), "--no-write"]) == 0
    assert capsys.readouterr().out.strip() == res.table().strip()
    g = {r["gamma0"]: r for r in res.groups}
    # binomial standard error sqrt(p(1-p)/(n-1)): 3 of 3 absorbing at 0.01 → 0, 0 of 3 at 0.02 → 0
    assert g[0.01]["fraction_absorbing_se"] == 0.0 and g[0.02]["fraction_absorbing_se"] == 0.0
    mixed = jamshear.analyze(tmp / "a.h5", d_c=1e-3 * 1.5)  # 0.02: plastic sample absorbs
    assert {r["gamma0"]: r["fraction_absorbing"] for r in mixed.groups} == {0.01: 1.0, 0.02: 1.0}


def test_bad_inputs_exit_2(tmp_path, capsys):
    assert cli.main(["analyze", str(tmp_path / "missing.h5")]) == 2
    write_h5(tmp_path / "x.h5", {"G_storage": np.zeros(2)}, {"omega": 1.0}, kind="run")
    assert cli.main(["analyze", str(tmp_path / "x.h5")]) == 2
    assert "lacks datasets" in capsys.readouterr().err
