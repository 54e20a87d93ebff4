"""The public API a notebook user gets (issue 14 item 1): names, the README's Python
example end to end, the typed result and its file round trip, units on every dataset,
data frames and figures of a result."""

import importlib
import pkgutil
import re
from pathlib import Path

import h5py
import numpy as np
import pytest

import jamshear
from jamshear import schema

ROOT = Path(__file__).resolve().parents[1]


def readme_python_blocks():
    """Every ```python block of README.md (the '## Python' section holds the first)."""
    text = (ROOT / "README.md").read_text()
    assert "```python" in text.split("\n## Python\n", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"^```python[ \t]*\n(.*?)^```[ \t]*$", text, flags=re.M | re.S)


@pytest.fixture(scope="module")
def readme(tmp_path_factory):
    """Run the README's Python blocks as a user would, in order in one namespace (this is
    their living-docs test: tests/test_docs.py leaves README.md to this module).
    The compilation cache the example turns on goes to a directory of this test session,
    not the user's home."""
    blocks = readme_python_blocks()
    assert blocks, "README.md has no ```python block under '## Python'"
    mp = pytest.MonkeyPatch()
    mp.setenv("JAMSHEAR_CACHE_DIR", str(tmp_path_factory.mktemp("jax-cache")))
    mp.setenv("MPLBACKEND", "Agg")
    ns = {"__name__": "__readme__"}
    try:
        for k, code in enumerate(blocks):
            exec(compile(code, f"README.md, python block {k}", "exec"), ns)
    finally:
        mp.undo()
    return ns


ENABLE_CACHE = """
import sys, jax, jax.numpy as jnp, jamshear
where = jamshear.enable_compilation_cache(sys.argv[1])
hits = []
jax.monitoring.register_event_listener(lambda e, **kw: hits.append(e))
jax.jit(lambda x: jnp.cos(x) * 2.0 + 1.0)(jnp.ones(5)).block_until_ready()
print(where, hits.count("/jax/compilation_cache/cache_hits"))
"""


def test_compilation_cache_is_used_by_the_next_process(tmp_path):
    """enable_compilation_cache: the first process writes the compiled program into the
    directory, a second one loads it from there (a cache hit) instead of compiling."""
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k != "JAMSHEAR_CACHE_DIR"}
    d = tmp_path / "cache"
    out = [subprocess.run([sys.executable, "-c", ENABLE_CACHE, str(d)], env=env, text=True,
                          capture_output=True, timeout=300) for _ in range(2)]
    assert all(r.returncode == 0 for r in out), [r.stderr for r in out]
    (w1, h1), (w2, h2) = (r.stdout.split() for r in out)
    assert w1 == w2 == str(d) and any(d.iterdir())
    assert int(h1) == 0 and int(h2) >= 1  # jnp.ones and the jitted function: hits, not compiles


def test_public_names_are_objects_and_never_modules():
    # a submodule jamshear.X, once imported, is bound to the attribute jamshear.X
    modules = {m.name for m in pkgutil.iter_modules(jamshear.__path__)}
    for name in jamshear.__all__:
        obj = getattr(jamshear, name)
        assert not isinstance(obj, type(jamshear)), name
        assert name not in modules, f"jamshear.{name} is also a module name"
    importlib.import_module("jamshear.oscillatory")  # importing submodules rebinds nothing
    importlib.import_module("jamshear.analysis.report")
    assert callable(jamshear.run) and jamshear.run.__module__ == "jamshear.oscillatory"
    assert callable(jamshear.analyze)


def test_readme_example_runs_and_returns_a_typed_result(readme):
    res, report = readme["res"], readme["report"]
    assert isinstance(res, jamshear.RunResult)
    S, N, K = 4, readme["pk"].positions.shape[1], res.K  # 4 samples of the README's disks
    assert res.G_storage.shape == (S,) and res.fourier_a.shape == (S, K, N, 2)
    assert res.G_storage_n_cycle.shape == (S, 2, K)
    # the last-cycle moduli are the first harmonic of the last cycle's record
    np.testing.assert_array_equal(res.G_storage, res.G_storage_n_cycle[:, -1, 0])
    # small-amplitude G' is positive and G'' at ω = 0.1 is not negligible (viscous)
    assert np.all(res.G_storage[:2] > 0) and np.all(res.G_loss[:2] > 0)
    # the analysis: one group per γ0, all samples counted, theory finite
    assert [g["gamma0"] for g in report.groups] == [1e-3, 2e-2]
    assert all(g["samples"] == 2 for g in report.groups)
    assert np.all(np.isfinite(report.samples[0]["G_T"]))
    table = report.table()
    assert "[k]" in table and "legend:" in table and "nan" not in table.split("legend:")[0]
    assert (readme["out"] / "moduli.png").stat().st_size > 1000
    df = readme["frame"]
    assert list(df["gamma0"]) == list(res.gamma0)
    np.testing.assert_array_equal(df["G_storage"].to_numpy(), res.G_storage)


def test_read_run_gives_back_what_write_run_wrote(readme, tmp_path):
    out = readme["out"]
    back = jamshear.read_run(out / "run.h5")
    fresh = readme["res"]
    assert set(back.data) == set(fresh.data)
    for name, arr in fresh.data.items():
        np.testing.assert_array_equal(back.data[name], arr, err_msg=name)
    assert back.attrs["omega"] == 0.1 and back.attrs["cycles"] == 2
    # a subset of samples, written and read again
    sub = back.select([1, 3])
    jamshear.write_run(tmp_path / "sub.h5", sub)
    again = jamshear.read_run(tmp_path / "sub.h5")
    np.testing.assert_array_equal(again.G_storage, back.G_storage[[1, 3]])
    np.testing.assert_array_equal(again.trajectory_theta, back.trajectory_theta)
    assert again.attrs["samples"] == 2 and "gamma0" not in again.attrs  # 1e-3 and 2e-2


def test_every_dataset_of_run_and_packing_files_has_units(readme, tmp_path):
    pk, stats = readme["pk"], readme["stats"]
    jamshear.write_packings(tmp_path / "pk.h5", pk,
                            {"pressure": stats.pressure, "z": stats.z, "energy": stats.energy},
                            {"N": pk.positions.shape[1]})
    for path, kind in ((readme["out"] / "run.h5", "run"), (tmp_path / "pk.h5", "packings")):
        known = schema.by_name(kind)
        names = []
        with h5py.File(path) as f:
            f.visititems(lambda n, o: names.append((n, o.attrs.get("units")))
                         if isinstance(o, h5py.Dataset) else None)
        assert names
        for n, u in names:
            assert isinstance(u, str) and u, f"{path.name}:{n} has no units"
            assert u == known[n].units, n


def test_docs_file_format_shows_the_schema_tables():
    text = (ROOT / "docs" / "file-format.md").read_text()
    for kind in ("packings", "run", "analysis"):
        block = f"<!-- schema:{kind} -->\n{schema.markdown(kind)}\n<!-- /schema:{kind} -->"
        assert block in text, f"docs/file-format.md: regenerate the {kind} table with " \
                              "`python -m jamshear.schema`"


def test_to_xarray_labels_cycles_and_harmonics(readme):
    pytest.importorskip("xarray")
    res = readme["res"]
    ds = res.to_xarray()
    assert ds["G_storage_n_cycle"].dims == ("sample", "cycle", "n")
    assert list(ds["n"].values) == list(range(1, res.K + 1))
    assert ds["G_storage"].attrs["units"] == "k"
    np.testing.assert_array_equal(ds["G_loss_n"].sel(n=1).values, res.G_loss)
    np.testing.assert_array_equal(ds["gamma0"].values, res.gamma0)


def test_missing_optional_package_names_the_extra(readme, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "xarray", None)
    with pytest.raises(ImportError, match=r"jamshear\[frames\]"):
        readme["res"].to_xarray()


def test_old_dict_access_still_works_but_warns(readme):
    res = readme["res"]
    with pytest.warns(DeprecationWarning):
        d = res["data"]
    np.testing.assert_array_equal(d["fourier/R"], res.fourier_R)
