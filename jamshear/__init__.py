"""jamshear: jammed athermal disks under oscillatory shear, in JAX.

Precision is explicit: jamshear never changes JAX's global flags on import. Call
:func:`enable_x64` (or ``jax.config.update("jax_enable_x64", True)``) before creating
arrays; public constructors refuse float32 state unless asked for it.

Public API (a notebook needs nothing else; each name is imported on first use):

- packings: :func:`prepare`, :func:`relax`, :func:`read_packings`, :func:`write_packings`,
  :class:`Packings`
- runs: :func:`make_config`, :func:`run` (overdamped or underdamped oscillatory shear),
  :func:`run_aqs`; each returns a :class:`RunResult`; :func:`write_run`, :func:`read_run`
- analysis of a run: :func:`analyze` → :class:`Analysis` (what ``jamshear analyze`` prints)
- figures: module :mod:`jamshear.plot` (``plot.moduli(result)``, ``plot.trajectory``, …)
- physics on arrays: modules :mod:`jamshear.space`, :mod:`jamshear.pairs`,
  :mod:`jamshear.energy`, :mod:`jamshear.dynamics`, :mod:`jamshear.analysis`
- errors: :class:`ParameterError` (bad input), :class:`FileFormatError` (bad file)

Module names never equal public function names (the oscillatory protocol lives in
:mod:`jamshear.oscillatory`, its function is :func:`jamshear.run`).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

__version__ = "0.1.0"

# name → module holding it. Imported on first use so that ``import jamshear`` (and every
# ``jamshear`` command, ``--help`` included) does not pay for importing JAX and jax-md.
_EXPORTS = {
    "prepare": "jamshear.packing", "relax": "jamshear.packing",
    "read_packings": "jamshear.io", "write_packings": "jamshear.io", "Packings": "jamshear.io",
    "FileFormatError": "jamshear.io",
    "make_config": "jamshear.oscillatory", "run": "jamshear.oscillatory",
    "run_aqs": "jamshear.aqs",
    "RunResult": "jamshear.result", "read_run": "jamshear.result",
    "write_run": "jamshear.runfile",
    "analyze": "jamshear.analysis.report", "Analysis": "jamshear.analysis.report",
    "ParameterError": "jamshear.checks",
}

if TYPE_CHECKING:  # the same names, for type checkers and editors
    from jamshear.analysis.report import Analysis, analyze
    from jamshear.aqs import run_aqs
    from jamshear.checks import ParameterError
    from jamshear.io import FileFormatError, Packings, read_packings, write_packings
    from jamshear.oscillatory import make_config, run
    from jamshear.packing import prepare, relax
    from jamshear.result import RunResult, read_run
    from jamshear.runfile import write_run


def enable_x64() -> None:
    """Turn on float64 in JAX (``jax_enable_x64``), which jamshear requires."""
    import jax

    jax.config.update("jax_enable_x64", True)


def __getattr__(name):
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name]), name)
        globals()[name] = value  # later lookups are plain attribute reads
        return value
    raise AttributeError(f"module 'jamshear' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))


__all__ = ["__version__", "enable_x64", *_EXPORTS]
