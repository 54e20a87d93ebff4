"""jamshear: jammed athermal disks under oscillatory shear, in JAX.

Precision is explicit: jamshear never changes JAX's global flags on import. Call
:func:`enable_x64` (or ``jax.config.update("jax_enable_x64", True)``) before creating
arrays; public constructors refuse float32 state unless asked for it. In a notebook,
:func:`enable_compilation_cache` keeps compiled programs on disk (as the ``jamshear``
command does by default), so a restarted kernel does not compile them again.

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


def cache_location():
    """Where jamshear keeps JAX's persistent compilation cache: ``$JAMSHEAR_CACHE_DIR``,
    else ``$XDG_CACHE_HOME/jamshear/jax`` (``~/.cache/jamshear/jax``). Returns a Path."""
    import os
    from pathlib import Path

    if os.environ.get("JAMSHEAR_CACHE_DIR"):
        return Path(os.environ["JAMSHEAR_CACHE_DIR"]).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base).expanduser() / "jamshear" / "jax"


def enable_compilation_cache(path=None) -> str:
    """Turn on JAX's persistent compilation cache in ``path`` (default
    :func:`cache_location`), for every compilation however short: a run compiles a few
    hundred small programs, and a later process (a restarted notebook kernel) with the
    same shapes loads them instead of compiling (benchmarks/README.md, "Start-up": the
    second ``jamshear run`` compiled 1.15 s instead of 20 s). Sets JAX's global
    ``jax_compilation_cache_dir`` and its two size thresholds; a directory JAX was
    already given is kept. Call it before the first computation: JAX decides once per
    process, at its first compilation, whether to use the cache. Returns the directory in
    use. Raises OSError when ``path`` cannot be created."""
    import jax

    if jax.config.jax_compilation_cache_dir:
        return str(jax.config.jax_compilation_cache_dir)
    from pathlib import Path

    d = Path(path).expanduser() if path is not None else cache_location()
    d.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(d))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return str(d)


def __getattr__(name):
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name]), name)
        globals()[name] = value  # later lookups are plain attribute reads
        return value
    raise AttributeError(f"module 'jamshear' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))


__all__ = ["__version__", "enable_x64", "enable_compilation_cache", "cache_location", *_EXPORTS]
