"""``jamshear prepare``: file schema, bad input, help text (issue 2)."""

import subprocess
import sys

import h5py
import numpy as np
import pytest

from jamshear import cli
from jamshear.io import SCHEMA_VERSION, read_packings

PREPARE_OPTIONS = ["--n", "--phi", "--samples", "--seed", "--out", "--phi-start", "--dphi",
                   "--ftol", "--phi-j", "--quiet"]


@pytest.fixture(scope="module")
def prepared_file(tmp_path_factory):
    out = tmp_path_factory.mktemp("prep") / "packings.h5"
    rc = cli.main(["prepare", "--n", "16", "--phi", "0.87", "--samples", "2", "--seed", "5",
                   "--out", str(out), "--quiet"])
    assert rc == 0
    return out


def test_prepare_writes_documented_schema(prepared_file):
    with h5py.File(prepared_file, "r") as f:
        pos, diam = f["positions"][()], f["diameters"][()]
        L, phi = f["box_size"][()], f["phi"][()]
        attrs = dict(f.attrs)
        units = {name: f[name].attrs.get("units") for name in f}
    assert pos.shape == (2, 16, 2) and diam.shape == (2, 16)
    assert L.shape == (2,) and phi.shape == (2,)
    assert all(a.dtype == np.float64 for a in (pos, diam, L, phi))
    assert np.all((pos >= 0) & (pos < L[:, None, None]))
    np.testing.assert_allclose(np.sum(np.pi * diam**2 / 4, axis=1) / L**2, phi, rtol=1e-14)
    np.testing.assert_allclose(phi, 0.87, rtol=1e-14)
    assert attrs["kind"] == "packings" and attrs["schema_version"] == SCHEMA_VERSION
    for key in ["version", "seed", "N", "k", "phi_target", "phi_start", "dphi", "ftol",
                "samples", "minimizer"]:
        assert key in attrs, key
    assert (attrs["seed"], attrs["N"], attrs["k"], attrs["samples"]) == (5, 16, 1.0, 2)
    assert all(u is not None for u in units.values()), units
    assert units["positions"] == "d0" and units["phi"] == "1"
    pk, a2 = read_packings(prepared_file)
    np.testing.assert_array_equal(pk.positions, pos)
    assert a2["N"] == 16


def test_prepare_is_reproducible(prepared_file, tmp_path):
    out = tmp_path / "again.h5"
    assert cli.main(["prepare", "--n", "16", "--phi", "0.87", "--samples", "2", "--seed", "5",
                     "--out", str(out), "--quiet"]) == 0
    a, _ = read_packings(prepared_file)
    b, _ = read_packings(out)
    np.testing.assert_array_equal(a.positions, b.positions)


@pytest.mark.parametrize("args, name", [
    (["--n", "15", "--phi", "0.87"], "N"),
    (["--n", "0", "--phi", "0.87"], "N"),
    (["--n", "-8", "--phi", "0.87"], "N"),
    (["--n", "16", "--phi", "0"], "phi"),
    (["--n", "16", "--phi", "-0.3"], "phi"),
    (["--n", "16", "--phi", "1"], "phi"),
    (["--n", "16", "--phi", "1.5"], "phi"),
    (["--n", "16", "--phi", "0.87", "--samples", "0"], "samples"),
])
def test_bad_input_exit_2_and_nothing_written(args, name, tmp_path, capsys):
    out = tmp_path / "p.h5"
    rc = cli.main(["prepare", *args, "--out", str(out), "--quiet"])
    assert rc == 2
    err = capsys.readouterr().err
    assert f"{name}=" in err and "error" in err
    assert list(tmp_path.iterdir()) == []  # no file, no temporary left over


@pytest.mark.parametrize("argv, needle", [
    (["prepare", "--n", "16", "--phi", "0.87", "--bogus", "1"], "--bogus"),
    (["prepare", "--n", "16", "--phi", "0.87", "--nn", "1"], "--nn"),
    (["prepare", "--n", "sixteen", "--phi", "0.87"], "--n"),
    (["prepare", "--phi", "0.87"], "--n"),
    (["frobnicate"], "frobnicate"),
])
def test_unknown_or_malformed_options_exit_2(argv, needle, tmp_path, capsys):
    out = tmp_path / "p.h5"
    with pytest.raises(SystemExit) as e:
        cli.main([*argv, "--out", str(out)])
    assert e.value.code == 2
    assert needle in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_help_lists_every_option(capsys):
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command").choices["prepare"]
    for argv, p in [(["--help"], parser), (["prepare", "--help"], sub)]:
        with pytest.raises(SystemExit) as e:
            cli.main(argv)
        assert e.value.code == 0
        text = capsys.readouterr().out
        for action in p._actions:
            for opt in action.option_strings:
                assert opt in text, (argv, opt)
            if action.option_strings:
                assert action.help, (argv, action.dest)  # every option is described
            for choice in getattr(action, "_choices_actions", []):  # subcommands
                assert choice.dest in text and choice.help, (argv, choice.dest)
    assert "prepare" in parser.format_help()
    text = sub.format_help()
    for opt in PREPARE_OPTIONS:  # the documented options of issue 2 are all there
        assert opt in text, opt


def test_console_entry_point_subprocess(tmp_path):
    """The real process: a bad parameter exits 2 with one clear line and no traceback."""
    out = tmp_path / "p.h5"
    proc = subprocess.run(
        [sys.executable, "-m", "jamshear.cli", "prepare", "--n", "7", "--phi", "0.87",
         "--out", str(out)], capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 2, proc.stderr
    assert "N=7" in proc.stderr and "Traceback" not in proc.stderr
    assert not out.exists()
