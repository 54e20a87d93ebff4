"""Every invalid parameter of every subcommand: exit 2, one line naming the parameter,
its value and the allowed range, no traceback, nothing left at --out (issue 9 §1)."""

import h5py
import numpy as np
import pytest

import clitools
from jamshear import cli
from jamshear.io import Packings, write_h5, write_packings

N, S = 36, 2


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """A packing file (large/small checkerboard on a 6 × 6 square lattice at φ = 0.87,
    every nearest pair overlapping by 0.03 d0: no relaxation needed to validate) and a
    minimal run file with the datasets `jamshear analyze` requires."""
    d = tmp_path_factory.mktemp("inputs")
    ij = np.stack(np.meshgrid(np.arange(6), np.arange(6), indexing="ij"), -1).reshape(-1, 2)
    large = (ij.sum(1) % 2) == 0
    order = np.r_[np.nonzero(large)[0], np.nonzero(~large)[0]]  # large disks first
    diam = np.tile(np.where(large[order], 1.0, 1 / 1.4), (S, 1))
    L = np.sqrt(np.sum(np.pi * diam[0] ** 2 / 4) / 0.87)
    pos = (ij[order] + 0.5) * L / 6
    pk = Packings(np.stack([pos] * S), diam, np.full(S, L), np.full(S, 0.87))
    write_packings(d / "pk.h5", pk, {}, {"N": N})
    run = {name: np.zeros(S) for name in ("G_storage", "G_loss", "N_cc", "phi", "gamma0",
                                           "box_size")}
    run.update({"G_storage_n": np.zeros((S, 5)), "G_loss_n": np.zeros((S, 5)),
                "strobe_positions": np.zeros((S, 3, N, 2)), "fourier/R": np.zeros((S, N, 2)),
                "fourier/a": np.zeros((S, 5, N, 2)), "fourier/b": np.zeros((S, 5, N, 2)),
                "diameters": diam})
    write_h5(d / "run.h5", run, {"omega": 0.5}, kind="run")
    return {"pk": str(d / "pk.h5"), "run": str(d / "run.h5")}


def _cli(argv, capsys):
    """(exit status, stderr) of the in-process CLI; argparse errors raise SystemExit."""
    rc, _, err = clitools.call(argv, capsys)
    return rc, err


def _check(rc, err, needles, out_dir):
    assert rc == 2, err
    assert "Traceback" not in err
    line = err.strip().splitlines()[-1]  # argparse prints its usage lines before it
    assert line.startswith("jamshear"), err
    for needle in needles:
        assert needle in line, (needle, err)
    assert [p.name for p in out_dir.iterdir()] == [], "something was left at --out"


# Euler: the Δt stability check below is Euler's (RKC's dt is only its phase grid)
RUN = ["--gamma0", "0.05", "--omega", "0.5", "--cycles", "2", "--integrator", "euler"]

RUN_CASES = [
    # gamma0: [0, 0.5] (tilted box = Lees–Edwards only while |γ| ≤ 1/2)
    (["--gamma0", "-0.1"], ["gamma0=-0.1", "[0, 0.5]"]),
    (["--gamma0", "0.6"], ["gamma0=0.6", "[0, 0.5]"]),
    (["--gamma0", "nan"], ["gamma0=nan", "[0, 0.5]"]),
    (["--gamma0", "abc"], ["--gamma0", "'abc'"]),
    # omega: (0, inf), and at least 8 and at most 2^31 - 1 steps per cycle
    (["--omega", "0"], ["omega=0", "(0, inf)"]),
    (["--omega", "-1"], ["omega=-1", "(0, inf)"]),
    (["--omega", "inf"], ["omega=inf", "(0, inf)"]),
    (["--omega", "100"], ["omega=100", "dt=0.05", "need ≥ 8"]),
    (["--omega", "1e-12"], ["omega=1e-12", "dt=0.05", "steps per cycle"]),
    # dt: (0, inf) and below the Euler stability limit 2ζ/λ_max
    (["--dt", "0"], ["dt=0", "(0, inf)"]),
    (["--dt", "-0.05"], ["dt=-0.05", "(0, inf)"]),
    (["--dt", "1.5", "--omega", "0.2"], ["dt=1.5", "stability limit", "(0, "]),
    # atol (rkc's tolerance on positions): (0, 1e-3) d0
    (["--atol", "0"], ["atol=0", "(0, 0.001)"]),
    (["--atol", "1e-3"], ["atol=0.001", "(0, 0.001)"]),
    # cycles: integer in [1, inf)
    (["--cycles", "0"], ["cycles=0", "[1, inf)"]),
    (["--cycles", "-3"], ["cycles=-3", "[1, inf)"]),
    (["--cycles", "1.5"], ["--cycles", "'1.5'"]),
    # K: integer in [1, 64]
    (["--K", "0"], ["K=0", "[1, 64]"]),
    (["--K", "65"], ["K=65", "[1, 64]"]),
    # sample indices: in 0..S-1 of the file
    (["--samples", "2"], ["samples='2'", "0..1"]),
    (["--samples", "0-5"], ["samples='0-5'", "[2, 3, 4, 5]", "0..1"]),
    (["--samples", "x"], ["samples='x'", "0..1"]),
    (["--samples", ","], ["samples=','", "nothing", "0..1"]),
    # record options
    (["--record-cycles", "3"], ["record_cycles=3", "[0, 2]"]),
    (["--record-cycles", "-1"], ["record_cycles=-1", "[0, 2]"]),
    (["--record-phases", "1"], ["record_phases=1", "[2, 252]"]),
    (["--record-phases", "1000"], ["record_phases=1000", "[2, 252]"]),
    # skin (0, 5], chunk steps [0, inf), checkpoint interval [0, inf)
    (["--skin", "0"], ["skin=0", "(0, 5]"]),
    (["--skin", "6"], ["skin=6", "(0, 5]"]),
    (["--chunk-steps", "-1"], ["chunk_steps=-1", "[0, inf)"]),
    (["--checkpoint-interval", "-1"], ["checkpoint_interval=-1", "[0, inf)"]),
    (["--checkpoint-interval", "nan"], ["checkpoint_interval=nan", "[0, inf)"]),
    # unknown and malformed options
    (["--bogus", "1"], ["--bogus"]),
    (["--gama0", "0.1"], ["--gama0"]),
]


@pytest.mark.parametrize("extra, needles", RUN_CASES, ids=lambda v: " ".join(v)[:40])
def test_run_rejects(extra, needles, files, tmp_path, capsys):
    argv = ["run", files["pk"], *RUN, *extra, "--out", str(tmp_path / "r.h5"), "--quiet"]
    _check(*_cli(argv, capsys), needles, tmp_path)


@pytest.mark.parametrize("argv, needles", [
    (["run", "{pk}", "--omega", "0.5", "--cycles", "2"], ["--gamma0", "required"]),
    (["run", "{missing}", *RUN], ["file not found", "missing.h5"]),
    (["run", "{run}", *RUN], ["run.h5", "is a run file, expected packings"]),
    (["run", "{pk}", *RUN, "--resume", "--checkpoint", "{pk}"], ["pk.h5", "not a jamshear checkpoint"]),
], ids=["missing-option", "missing-file", "wrong-kind", "not-a-checkpoint"])
def test_run_rejects_inputs(argv, needles, files, tmp_path, capsys):
    sub = dict(files, missing=str(tmp_path.parent / "missing.h5"))
    argv = [a.format(**sub) for a in argv] + ["--out", str(tmp_path / "r.h5"), "--quiet"]
    _check(*_cli(argv, capsys), needles, tmp_path)


def test_run_rejects_unwritable_outputs(files, tmp_path, capsys):
    """--out a directory, under a file, or equal to --checkpoint: refused before any work."""
    (tmp_path / "d").mkdir()
    (tmp_path / "f").write_text("x")
    for out, extra, needle in [
        (tmp_path / "d", [], "is a directory"),
        (tmp_path / "f" / "r.h5", [], "is not a directory"),
        (tmp_path / "r.h5", ["--checkpoint", str(tmp_path / "r.h5")], "must differ from --out"),
    ]:
        rc, err = _cli(["run", files["pk"], *RUN, "--out", str(out), *extra, "--quiet"], capsys)
        assert rc == 2 and needle in err and "Traceback" not in err, err
        assert sorted(p.name for p in tmp_path.iterdir()) == ["d", "f"]
        assert list((tmp_path / "d").iterdir()) == [] and (tmp_path / "f").read_text() == "x"


PREPARE_CASES = [
    (["--n", "15", "--phi", "0.87"], ["N=15", "even", "[2, inf)"]),
    (["--n", "0", "--phi", "0.87"], ["N=0", "[2, inf)"]),
    (["--n", "16", "--phi", "nan"], ["phi=nan", "(0, 1)"]),
    (["--n", "16", "--phi", "1"], ["phi=1", "(0, 1)"]),
    (["--n", "16", "--phi", "0.87", "--samples", "-1"], ["samples=-1", "[1, inf)"]),
    (["--n", "16", "--phi", "0.87", "--seed", "-1"], ["seed=-1", "[0, 9223372036854775807]"]),
    (["--n", "16", "--phi", "0.87", "--seed", str(2**64)], ["seed=", "[0, 9223372036854775807]"]),
    (["--n", "16", "--phi", "0.87", "--phi-start", "0"], ["phi_start=0", "(0, 1)"]),
    (["--n", "16", "--phi", "0.87", "--phi-start", "0.9"], ["phi_start=0.9", "phi=0.87"]),
    (["--n", "16", "--phi", "0.87", "--dphi", "0"], ["dphi=0", "(0, 0.01]"]),
    (["--n", "16", "--phi", "0.87", "--dphi", "0.1"], ["dphi=0.1", "(0, 0.01]"]),
    (["--n", "16", "--phi", "0.87", "--ftol", "0"], ["ftol=0", "(0, 1e-06]"]),
    (["--n", "16", "--phi", "0.87", "--ftol", "1e-3"], ["ftol=0.001", "(0, 1e-06]"]),
    (["--n", "16", "--phi", "0.87", "--seed", "1.5"], ["--seed", "'1.5'"]),
]


@pytest.mark.parametrize("args, needles", PREPARE_CASES, ids=lambda v: " ".join(v)[-30:])
def test_prepare_rejects(args, needles, tmp_path, capsys):
    argv = ["prepare", *args, "--out", str(tmp_path / "p.h5"), "--quiet"]
    _check(*_cli(argv, capsys), needles, tmp_path)


LINEAR_CASES = [
    (["--omega", "0"], ["--omega=0", "(0, inf)"]),
    (["--omega", "0.1", "-1"], ["--omega=-1", "(0, inf)"]),
    (["--cycle", "0"], ["--cycle=0", "[1, inf)"]),
    (["--k", "0"], ["--k=0", "(0, inf)"]),
    (["--zeta", "-1"], ["--zeta=-1", "(0, inf)"]),
    (["--samples", "2"], ["--samples index 2", "[0, 1]"]),
    (["--samples", "-1"], ["--samples index -1", "[0, 1]"]),
    (["--bogus"], ["--bogus"]),
]


@pytest.mark.parametrize("args, needles", LINEAR_CASES, ids=lambda v: " ".join(v)[:30])
def test_linear_rejects(args, needles, files, tmp_path, capsys):
    _check(*_cli(["linear", files["pk"], *args], capsys), needles, tmp_path)


def test_analyze_rejects(files, tmp_path, capsys):
    for argv, needles in [
        (["analyze", files["run"], "--d-c", "0"], ["--d-c=0", "(0, inf)"]),
        (["analyze", files["run"], "--d-c=-1e-4"], ["--d-c=-0.0001", "(0, inf)"]),
        (["analyze", files["pk"]], ["pk.h5", "is a packings file, expected run"]),
        (["analyze", str(tmp_path / "none.h5")], ["file not found", "none.h5"]),
        (["analyze", files["run"], "--json", "--csv"], ["--csv", "not allowed"]),
    ]:
        _check(*_cli(argv, capsys), needles, tmp_path)
    with h5py.File(files["run"], "r") as f:
        assert "analysis" not in f  # a refused analysis writes nothing back


def test_demo_rejects_odd_n_and_leaves_nothing(tmp_path, capsys):
    out = tmp_path / "demo"
    rc, err = _cli(["demo", "--n", "7", "--out", str(out)], capsys)
    assert rc == 2 and "N=7" in err
    assert not out.exists()


def test_debug_flag_shows_the_traceback(files, tmp_path):
    from jamshear.checks import ParameterError

    with pytest.raises(ParameterError, match="gamma0=-0.1"):
        cli.main(["--debug", "run", files["pk"], *RUN, "--gamma0", "-0.1",
                  "--out", str(tmp_path / "r.h5")])
