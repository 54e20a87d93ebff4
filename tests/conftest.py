"""Test-only set-up: float64 on (the library itself never touches jax.config), and one
persistent compilation cache for the whole test session."""

import os
import shutil
import tempfile
from pathlib import Path

import jax
import numpy as np
import pytest

import jamshear

jax.config.update("jax_enable_x64", True)

# Independent reference data, vendored with its provenance (tests/data/reference/PROVENANCE.md).
REFERENCE = Path(__file__).resolve().parent / "data" / "reference"

# The session's compilation cache: a fresh directory per `pytest` invocation, made by the
# process that starts it (the xdist controller, or the only process) and inherited by
# the xdist workers and by every subprocess a test starts (JAMSHEAR_CACHE_DIR is where
# `jamshear` as a program caches). Compiling dominates the suite (a tiny run compiles
# for ~1 min, runs for seconds), and the same programs recur: Euler chunks are jitted
# anew per run, jax.clear_caches() (tests/test_cells.py) drops the in-memory ones, and
# subprocesses start cold. Never the user's ~/.cache: nothing is carried from one
# session to the next, so every session compiles what it runs at least once.
_CACHE_ENV = "JAMSHEAR_TEST_SESSION_CACHE"


def _dist_given(config) -> bool:
    args = config.invocation_params.args
    return any(a == "-d" or a.startswith("--dist") for a in args)


def pytest_configure(config):
    # `pytest -n 2` (README, .ci/run) implies xdist's --dist load, which may give the tests of
    # one module to both workers: each then builds the module's fixtures (the README run
    # of test_api, the runs of test_run, test_faults, test_cli_run, ...) and compiles
    # its programs. One module, one worker (--dist loadfile), unless --dist is given.
    if getattr(config.option, "dist", "no") == "load" and not _dist_given(config):
        config.option.dist = "loadfile"
    if not os.environ.get(_CACHE_ENV):
        os.environ[_CACHE_ENV] = tempfile.mkdtemp(prefix="jamshear-test-jax-cache-")
        config._jamshear_cache_owner = os.environ[_CACHE_ENV]
    os.environ["JAMSHEAR_CACHE_DIR"] = os.environ[_CACHE_ENV]
    jamshear.enable_compilation_cache(os.environ[_CACHE_ENV])


def pytest_unconfigure(config):
    owned = getattr(config, "_jamshear_cache_owner", None)
    if owned:
        shutil.rmtree(owned, ignore_errors=True)
        os.environ.pop(_CACHE_ENV, None)


@pytest.fixture(scope="session")
def reference_packing():
    """The independent N = 256, φ = 0.87 packing of tests/data/reference/ and its numbers
    (computed outside jamshear: tests/data/reference/PROVENANCE.md)."""
    import json

    path = REFERENCE / "packing_N256_phi087.npz"
    d = np.load(path)
    ref = json.loads((REFERENCE / "reference.json").read_text())
    return {
        "positions": np.asarray(d["positions"], np.float64),
        "diameters": np.asarray(d["diameters"], np.float64),
        "L": float(d["L"]),
        "ref": ref,
    }


@pytest.fixture(scope="session")
def packings_n32_file(tmp_path_factory):
    """`jamshear prepare --n 32 --phi 0.87 --samples 2 --seed 3`, once per session (per
    xdist worker): the packing file the command-line tests run on (test_cli_run.py,
    test_faults.py). Modules take a copy; no test writes to this file."""
    from jamshear import cli

    path = tmp_path_factory.mktemp("pk-n32") / "pk.h5"
    assert cli.main(["prepare", "--n", "32", "--phi", "0.87", "--samples", "2", "--seed", "3",
                     "--out", str(path), "--quiet"]) == 0
    return path

