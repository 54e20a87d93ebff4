"""The house has floors: no import cycles inside jamshear/, no private JAX API.

A static check with ``ast`` (every ``import`` in a module, at the top or inside a function,
counts: a lazy import still ties two modules together), so it needs no imports itself.
"""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "jamshear"


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path, modules: set[str]) -> set[str]:
    """jamshear modules that ``path`` imports (``from a import b`` counts a.b when a.b is
    a module, else a)."""
    tree = ast.parse(path.read_text(), str(path))
    me = _module_name(path)
    pkg = me if path.name == "__init__.py" else me.rpartition(".")[0]
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                base = ".".join(up + ([base] if base else []))
            names = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base
                     for a in node.names]
        else:
            continue
        for n in names:
            while n and n not in modules:  # jamshear.a.b.func -> jamshear.a.b
                n = n.rpartition(".")[0]
            if n and n != me and not me.startswith(n + "."):  # a package's own __init__
                out.add(n)
    return out


def _graph():
    files = {_module_name(p): p for p in PACKAGE.rglob("*.py")}
    return {m: _imports(p, set(files)) for m, p in files.items()}


def _cycles(graph):
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, out, n = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = n[0]
        n[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_checker_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_reproduce_package_is_layered():
    g = _graph()
    assert "jamshear.reproduce.recipes" in g
    rp = "jamshear.reproduce."
    assert not {m for m in g[rp + "recipes"] if m.startswith(rp)}
    assert not {m for m in g[rp + "report"] if m.startswith(rp)}
    assert rp + "pipeline" not in g[rp + "figures"]


def test_no_import_cycles_in_jamshear():
    assert _cycles(_graph()) == []


def test_no_private_jax_api():
    bad = [str(p.relative_to(PACKAGE.parent)) for p in PACKAGE.rglob("*.py")
           if "jax._src" in p.read_text()]
    assert bad == []


APPS = ("jamshear.cli", "jamshear.commands", "jamshear.reproduce", "jamshear.sweep",
        "jamshear.distributed", "jamshear.__main__")  # __main__: `python -m jamshear`


def test_library_does_not_import_the_apps():
    """The apps (command line, reproduce, sweeps) sit on top of the library."""
    bad = {m: sorted(d for d in deps if d.startswith(APPS))
           for m, deps in _graph().items() if not m.startswith(APPS)}
    assert {m: d for m, d in bad.items() if d} == {}


def _fresh(code: str) -> str:
    import subprocess
    import sys

    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True, timeout=300).stdout


def test_jax_md_heavy_submodules_load_only_when_used():
    """jamshear needs jax_md.space and jax_md.minimize; jax-md's eagerly evaluated
    rigid_body tables, the nn models behind jax_md.energy (23 s of start-up on the
    loaded 2-core machine) and the SciPy behind jax_md.interpolate (0.5 s) run only when
    a user touches them (jamshear/_jaxmd.py), and then they work."""
    out = _fresh(
        "import sys, jamshear.space, jamshear.minimize, jamshear.packing, jamshear.engine\n"
        "from jamshear._jaxmd import DEFERRED, _Deferred\n"
        "print(all(type(sys.modules['jax_md.' + n]) is _Deferred for n in DEFERRED))\n"
        "print('e3nn_jax' in sys.modules, 'scipy' in sys.modules)\n"
        "import jax_md, jax_md.energy\n"
        "f = jax_md.energy.soft_sphere_pair\n"
        "print(type(sys.modules['jax_md.energy']) is not _Deferred, callable(f),\n"
        "      type(sys.modules['jax_md.rigid_body']) is _Deferred,\n"
        "      callable(jax_md.interpolate.spline))\n")
    assert out.split() == ["True", "False", "False", "True", "True", "True", "True"], out


@pytest.mark.slow  # imports all of jax-md (~25 s on the loaded machine)
def test_jax_md_imported_first_is_left_alone():
    """Imported before jamshear, jax-md is left as it is (nothing deferred), and a
    deferred module that a user touches (rigid_body) loads and works."""
    out = _fresh("import sys, jax_md, jamshear.space\n"
                 "from jamshear._jaxmd import _Deferred\n"
                 "print(any(type(m) is _Deferred for m in list(sys.modules.values())))\n")
    assert out.split() == ["False"], out
    out = _fresh("import jamshear.space, jax_md\n"
                 "print(hasattr(jax_md.rigid_body, 'RigidBody'))\n")
    assert out.split() == ["True"], out
