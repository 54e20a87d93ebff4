"""jax-md's ``space`` and ``minimize``, imported without the cost of the parts jamshear
does not use.

``import jax_md`` (0.2.x) runs its package ``__init__``, which imports every submodule:
``rigid_body`` evaluates its shape tables eagerly at import (about 120 tiny XLA
compilations), ``energy`` imports ``nn`` (e3nn-jax, haiku-style models) and
ml_collections, and ``interpolate`` imports ``scipy.interpolate`` (0.5 s; nothing else
in jamshear imports SciPy). On the 2-core machine that was 23 s of a fresh process's
start-up under load, 11 s with a warm compilation cache (benchmarks/README.md,
"Start-up"), paid by every ``jamshear`` command, notebook kernel and test subprocess, though
jamshear needs only ``jax_md.space`` (the sheared periodic space) and
``jax_md.minimize`` (FIRE). The same cost is reported for other command-line tools
built on jax-md (apax-hub/apax issue 132).

So, when jax-md has not been imported yet, its unused heavy submodules
(:data:`DEFERRED`) are put in ``sys.modules`` as deferred modules: real module objects
(name, spec and file set, as the import system makes them) whose code runs, by their
own loader, at the first access of any other attribute. ``import jax_md.energy`` and
``jax_md.rigid_body.…`` in a user's code therefore still work, and cost what they always
did, when used. (The standard library's ``importlib.util.LazyLoader`` does not do here:
the import statement in jax-md's ``__init__`` reads the module's ``__spec__``, which
makes a LazyLoader module load at once.) Nothing else about jax-md changes; if jax-md
was imported before jamshear, this does nothing. tests/test_layering.py checks both.
"""

from __future__ import annotations

import importlib.machinery
import importlib.util
import sys
import types

DEFERRED = ("energy", "interpolate", "nn", "rigid_body")
# what the import system itself looks up on a module; never a reason to load it
_IMPORT_ATTRS = frozenset({"__path__", "__file__", "__cached__", "__loader__", "__package__",
                           "__spec__", "__name__", "__builtins__"})


class _Deferred(types.ModuleType):
    """A module whose code runs at the first access of an attribute it lacks."""

    def __getattr__(self, attr):  # only called when the attribute is missing
        if attr in _IMPORT_ATTRS or self.__dict__.get("_jamshear_loaded"):
            raise AttributeError(f"module {self.__name__!r} has no attribute {attr!r}")
        self.__dict__["_jamshear_loaded"] = True
        self.__class__ = types.ModuleType  # from here on an ordinary module
        self.__spec__.loader.exec_module(self)
        return getattr(self, attr)


def _defer_unused_submodules() -> None:
    if "jax_md" in sys.modules:
        return
    top = importlib.util.find_spec("jax_md")  # a top-level spec: runs nothing
    if top is None or not top.submodule_search_locations:
        return
    for name in DEFERRED:
        full = f"jax_md.{name}"
        spec = importlib.machinery.PathFinder.find_spec(full, top.submodule_search_locations)
        if spec is None or spec.loader is None:
            continue
        module = importlib.util.module_from_spec(spec)
        module.__class__ = _Deferred
        sys.modules[full] = module


_defer_unused_submodules()

from jax_md import minimize, space  # noqa: E402

__all__ = ["minimize", "space"]
