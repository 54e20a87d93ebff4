"""Test-only set-up: float64 on (the library itself never touches jax.config)."""

from pathlib import Path

import jax
import numpy as np
import pytest

jax.config.update("jax_enable_x64", True)

# Independent reference data, vendored with its provenance (tests/data/reference/PROVENANCE.md).
REFERENCE = Path(__file__).resolve().parent / "data" / "reference"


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
