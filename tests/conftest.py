"""Test-only set-up: float64 on (the library itself never touches jax.config)."""

from pathlib import Path

import jax
import numpy as np
import pytest

jax.config.update("jax_enable_x64", True)

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
REFERENCE = SHARED / "reference"


@pytest.fixture(scope="session")
def reference_packing():
    """The independent N = 256, φ = 0.87 packing of ../shared/reference/ and its numbers."""
    import json

    path = REFERENCE / "packing_N256_phi087.npz"
    if not path.exists():
        pytest.skip(f"reference packing not found at {path}")
    d = np.load(path)
    ref = json.loads((REFERENCE / "reference.json").read_text())
    return {
        "positions": np.asarray(d["positions"], np.float64),
        "diameters": np.asarray(d["diameters"], np.float64),
        "L": float(d["L"]),
        "ref": ref,
    }
