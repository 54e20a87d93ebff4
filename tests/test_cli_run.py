"""The command line a LAMMPS / HOOMD-blue / jax-md user expects (issue 17): device and
cache settings, γ0 series, GSD frames, log lines, one writer per output, provenance."""

import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

import clitools
from jamshear import cli
from jamshear.checks import ParameterError

# Euler: the command line is tested here, and at ω = 0.5 Euler is the cheaper integrator
# (RKC's default path: tests/test_rkc.py)
RUN = ["--omega", "0.5", "--cycles", "2", "--record-phases", "8", "--chunk-steps", "40",
       "--integrator", "euler", "--quiet"]


@pytest.fixture(scope="module")
def packings(packings_n32_file, tmp_path_factory):
    """`jamshear prepare --n 32 --phi 0.87 --samples 2 --seed 3` (prepared once per session:
    tests/conftest.py), this module's copy."""
    return Path(shutil.copy2(packings_n32_file, tmp_path_factory.mktemp("pk") / "pk.h5"))


# ------------------------------------------------------------------ options and settings


@pytest.mark.parametrize("command", cli.COMMANDS)
def test_every_command_shows_and_takes_the_process_options(command):
    parser = cli.build_parser()
    sub = parser._subparsers._group_actions[0].choices[command]
    text = sub.format_help()
    assert "--cpu-devices" in text and "--no-cache" in text


def test_cpu_devices_before_or_after_the_command():
    p = cli.build_parser()
    base = ["run", "pk.h5", "--gamma0", "0.01", "--out", "x.h5"]
    assert p.parse_args(["--cpu-devices", "3", *base]).cpu_devices == 3
    assert p.parse_args([*base, "--cpu-devices", "3"]).cpu_devices == 3
    assert p.parse_args(["--cpu-devices", "2", *base, "--cpu-devices", "3"]).cpu_devices == 3
    assert p.parse_args(base).cpu_devices is None
    assert p.parse_args([*base, "--no-cache"]).no_cache is True
    assert p.parse_args(["--no-cache", *base]).no_cache is True


def test_cache_dir_location(monkeypatch, tmp_path):
    monkeypatch.delenv("JAMSHEAR_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cli.cache_dir() == tmp_path / "xdg" / "jamshear" / "jax"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert cli.cache_dir() == tmp_path / "home" / ".cache" / "jamshear" / "jax"
    monkeypatch.setenv("JAMSHEAR_CACHE_DIR", str(tmp_path / "mine"))
    assert cli.cache_dir() == tmp_path / "mine"


PROBE = textwrap.dedent("""
    import os, sys
    from jamshear import cli
    args = cli.build_parser().parse_args(sys.argv[1:])
    cli.apply_process_settings(args, program=True)
    import jax, jax.numpy as jnp
    jax.jit(lambda x: jnp.sin(x) * 3.0)(jnp.ones(7)).block_until_ready()
    print("DEVICES", len(jax.devices()), jax.devices()[0].platform)
""")


def _probe(argv, tmp_path, **env):
    e = {k: v for k, v in os.environ.items()
         if k not in ("XLA_FLAGS", "JAMSHEAR_CPU_DEVICES", "JAMSHEAR_NO_CACHE")}
    e.update(JAMSHEAR_CACHE_DIR=str(tmp_path / "cache"), **env)
    r = subprocess.run([sys.executable, "-c", PROBE, *argv], env=e, capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    line = [x for x in r.stdout.splitlines() if x.startswith("DEVICES")][-1].split()
    cache = tmp_path / "cache"
    return int(line[1]), line[2], (sorted(cache.iterdir()) if cache.exists() else [])


RUN_ARGV = ["run", "pk.h5", "--gamma0", "0.01", "--out", "x.h5"]


def test_default_is_one_device_per_core_and_the_cache(tmp_path):
    """As the program, `jamshear run` splits the CPU into one device per available core
    and caches compiled code in $JAMSHEAR_CACHE_DIR (a fresh process each)."""
    n, platform, cached = _probe(RUN_ARGV, tmp_path)
    if platform == "cpu":
        assert n == len(os.sched_getaffinity(0))
    assert any(p.name.startswith("jit_") for p in cached), cached


def test_cpu_devices_option_env_and_no_cache(tmp_path):
    assert _probe([*RUN_ARGV, "--cpu-devices", "3", "--no-cache"], tmp_path)[::2] == (3, [])
    assert _probe(RUN_ARGV, tmp_path, JAMSHEAR_CPU_DEVICES="2",
                  JAMSHEAR_NO_CACHE="1")[::2] == (2, [])
    # commands that do not shard a batch keep JAX's single default device
    n, _, _ = _probe(["linear", "pk.h5", "--no-cache"], tmp_path)
    assert n == 1


def test_in_process_call_after_jax_started_runs_on_its_devices(capsys, monkeypatch):
    """cli.main(argv) from Python with JAX already running: an explicit other count is
    refused (one line, exit 2, test_sweep.py), the default changes nothing."""
    import jax

    jax.devices()
    monkeypatch.delenv("JAMSHEAR_CACHE_DIR", raising=False)  # tests/conftest.py sets it
    args = cli.build_parser().parse_args(RUN_ARGV)
    flags = os.environ.get("XLA_FLAGS")
    assert cli.apply_process_settings(args, program=False) == {}
    assert os.environ.get("XLA_FLAGS") == flags
    monkeypatch.setenv("JAMSHEAR_CPU_DEVICES", "x")
    with pytest.raises(ParameterError, match="JAMSHEAR_CPU_DEVICES='x'"):
        cli.apply_process_settings(args, program=False)


def test_make_config_names_gamma0_count():
    from jamshear.oscillatory import make_config

    with pytest.raises(ParameterError, match=r"gamma0 has 2 values for samples=4"):
        make_config([1e-2, 1e-3], 1e-2, samples=4)
    assert make_config([1e-2], 1e-2, samples=3).gamma0 == (1e-2,) * 3


def test_examples_parse():
    from jamshear.sweep import load_config

    files = sorted((Path(__file__).parent.parent / "examples").glob("*.toml"))
    assert len(files) >= 3
    for f in files:
        cfg = load_config(f)
        assert cfg.n > 0 and cfg.gamma0 and cfg.phi and cfg.omega, f


# ------------------------------------------------------------------ a γ0 series


@pytest.fixture(scope="module")
def series(packings, tmp_path_factory):
    """2 packings × 2 amplitudes in one `jamshear run`, with GSD frames every 3 phases."""
    import contextlib
    import io

    d = tmp_path_factory.mktemp("series")
    out, dump = d / "run.h5", d / "traj.gsd"
    text = io.StringIO()
    with contextlib.redirect_stdout(text):  # not --quiet: log lines and the table
        rc = cli.main(["run", str(packings), "--gamma0", "0.01", "0.05", *RUN[:-1],
                       "--out", str(out), "--dump", str(dump), "--dump-every", "3",
                       "--dump-unit", "phases"])
    assert rc == 0
    return out, dump, text.getvalue()


def test_gamma0_series_crosses_amplitudes_with_packings(series, packings, tmp_path, capsys):
    out, _, _ = series
    from jamshear.io import read_packings

    pk, _ = read_packings(packings)
    with h5py.File(out) as f:
        np.testing.assert_array_equal(f["gamma0"][()], [0.01, 0.01, 0.05, 0.05])
        np.testing.assert_array_equal(f["box_size"][()], np.tile(pk.box_size, 2))
        assert list(np.asarray(f.attrs["samples_selected"])) == [0, 1, 0, 1]
        G = f["G_storage"][()]
    # sample 3 (packing 1, γ0 = 0.05) equals a run of that packing alone
    alone = tmp_path / "alone.h5"
    rc, _, err = clitools.call(["run", str(packings), "--samples", "1", "--gamma0", "0.05", *RUN,
                       "--out", str(alone)], capsys)
    assert rc == 0, err
    with h5py.File(alone) as f:
        np.testing.assert_allclose(f["G_storage"][()], G[3:], rtol=1e-10)


def test_log_lines_and_table(series):
    out, _, text = series
    lines = text.splitlines()
    head = next(i for i, x in enumerate(lines) if x.split()[:2] == ["cycle", "G_storage"])
    log = [x.split() for x in lines[head + 1: head + 3]]
    assert [int(x[0]) for x in log] == [1, 2]
    with h5py.File(out) as f:
        per_cycle, final = f["G_storage_cycle"][()], f["G_storage"][()]
    # the last log line's G' is the last cycle's modulus, mean over the samples
    np.testing.assert_allclose(float(log[1][1]), np.mean(final), rtol=1e-4)
    np.testing.assert_allclose(float(log[0][1]), np.mean(per_cycle[:, 0]), rtol=1e-4)
    assert any(x.startswith("G', G'': storage and loss moduli") and "[k]" in x and "[d0]" in x
               for x in lines)
    table = next(i for i, x in enumerate(lines) if x.split()[:2] == ["sample", "packing"])
    assert [x.split()[3] for x in lines[table + 1: table + 5]] == ["0.01", "0.01", "0.05",
                                                                  "0.05"]


def test_log_every(capsys):
    from jamshear.commands.run import _Log

    log = _Log(every=2, cycles=5)
    info = {"G_storage": np.array([1.0, 3.0]), "G_loss": np.array([0.5, 0.5]),
            "dr": np.array([1e-3, 3e-3]), "contacts": np.array([10, 20])}
    for c in range(1, 6):
        log.cycle_end(c, dict(info, wall_s=0.25 * c))
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split()[:6] == ["cycle", "G_storage", "G_loss", "dr", "contacts",
                                    "wall_s"]
    assert [x.split() for x in lines[1:]] == [["2", "2", "0.5", "2.000e-03", "15.0", "0.50"],
                                             ["4", "2", "0.5", "2.000e-03", "15.0", "1.00"],
                                             ["5", "2", "0.5", "2.000e-03", "15.0", "1.25"]]


def test_log_lines_carry_each_cycles_wall_time(packings, tmp_path, capsys):
    """The wall_s column of a real run: one value per cycle, positive, and together no
    more than the run's own wall time (each is the time since the previous cycle end)."""
    t = time.perf_counter()
    argv = [x for x in RUN if x != "--quiet"] + ["--cycles", "3", "--out", str(tmp_path / "r.h5")]
    assert cli.main(["run", str(packings), "--gamma0", "0.01", *argv]) == 0
    wall = time.perf_counter() - t
    out = capsys.readouterr()
    text = out.out + out.err
    lines = text.splitlines()
    head = next(i for i, x in enumerate(lines) if x.split()[:2] == ["cycle", "G_storage"])
    rows = [x.split() for x in lines[head + 1: head + 4]]
    assert [r[0] for r in rows] == ["1", "2", "3"], text
    walls = np.array([float(r[5]) for r in rows])
    assert np.all(walls > 0) and walls.sum() <= wall, (walls, wall)


def test_gsd_frames(series):
    """Frames every 3 phases of the 8-phase grid over 2 cycles; box tilt = γ0 sin(2π o/n)
    at step offset o = round(m n/8); the last frame at γ = 0 holds the run's final
    positions wrapped into the box (independent of the dump code: computed here)."""
    gsd_hoomd = pytest.importorskip("gsd.hoomd")
    out, dump, _ = series
    with h5py.File(out) as f:
        g0, L = f["gamma0"][()], f["box_size"][()]
        final, diam = f["final_positions"][()], f["diameters"][()]
        n_step = int(f.attrs["steps_per_cycle"])
    files = sorted(dump.parent.glob("traj.s*.gsd"))
    assert [p.name for p in files] == [f"traj.s{b:04d}.gsd" for b in range(4)]
    grid = [int(round(m * n_step / 8)) for m in range(8)]
    want = [(j // 8) * n_step + grid[j % 8] for j in range(0, 16, 3)]  # j = 0, 3, ..., 15
    for b, p in enumerate(files):
        with gsd_hoomd.open(str(p)) as t:
            steps = [int(fr.configuration.step) for fr in t]
            assert steps == want
            for fr in t:
                o = int(fr.configuration.step) % n_step
                box = fr.configuration.box
                assert box[0] == pytest.approx(L[b]) and box[1] == pytest.approx(L[b])
                assert box[3] == pytest.approx(g0[b] * np.sin(2 * np.pi * o / n_step),
                                               rel=1e-6, abs=1e-12)
                assert fr.particles.N == 32 and fr.configuration.dimensions == 2
                np.testing.assert_allclose(fr.particles.diameter, diam[b], rtol=1e-6)
                big = diam[b] > diam[b].min()
                np.testing.assert_array_equal(fr.particles.typeid, np.where(big, 0, 1))
                # inside the tilted box centred on 0: fractional coordinates in [-½, ½)
                sy = fr.particles.position[:, 1] / L[b]
                sx = fr.particles.position[:, 0] / L[b] - box[3] * sy
                assert np.all(np.abs(sx) <= 0.5 + 1e-6) and np.all(np.abs(sy) <= 0.5 + 1e-6)


# ------------------------------------------------------------------ one writer per output


def test_existing_output_refused_unless_overwrite(packings, tmp_path, capsys):
    out = tmp_path / "r.h5"
    out.write_bytes(b"earlier results")
    rc, _, err = clitools.call(["run", str(packings), "--gamma0", "0.02", *RUN, "--out", str(out)],
                      capsys)
    assert rc == 2 and str(out) in err and "--overwrite" in err, err
    assert out.read_bytes() == b"earlier results"
    assert not (tmp_path / "r.h5.lock").exists()  # released
    dump = tmp_path / "c.gsd"
    rc, _, err = clitools.call(["run", str(packings), "--gamma0", "0.02", *RUN, "--out", str(out),
                       "--overwrite", "--dump", str(dump)], capsys)
    assert rc == 0, err
    with h5py.File(out) as f:
        assert f.attrs["kind"] == "run"
    _check_cycle_frames(out, tmp_path, "c")
    # an existing dump is refused like an existing run file (before any work)
    rc, _, err = clitools.call(["run", str(packings), "--gamma0", "0.02", *RUN,
                       "--out", str(tmp_path / "other.h5"), "--dump", str(dump)], capsys)
    assert rc == 2 and "c.s0000.gsd" in err and "--overwrite" in err, err


def _check_cycle_frames(out, d, stem):
    """--dump-unit cycles: frames at the start and every cycle end (γ = 0) hold the
    run's stroboscopic positions wrapped into the box centred on 0; the last one the
    final positions."""
    gsd_hoomd = pytest.importorskip("gsd.hoomd")
    with h5py.File(out) as f:
        final, L, strobe = f["final_positions"][()], f["box_size"][()], f["strobe_positions"][()]
        n_step = int(f.attrs["steps_per_cycle"])
    for b in range(2):
        with gsd_hoomd.open(str(d / f"{stem}.s{b:04d}.gsd")) as t:
            assert [int(fr.configuration.step) for fr in t] == [0, n_step, 2 * n_step]
            for c, fr in enumerate(t):
                assert fr.configuration.box[3] == 0.0
                wrapped = (np.mod(strobe[b, c] / L[b], 1.0) - 0.5) * L[b]
                np.testing.assert_allclose(fr.particles.position[:, :2], wrapped, atol=1e-5)
            np.testing.assert_allclose(t[2].particles.position[:, :2],
                                       (np.mod(final[b] / L[b], 1.0) - 0.5) * L[b], atol=1e-5)


HOLDER = textwrap.dedent("""
    import sys, time
    from jamshear.io import output_lock
    with output_lock(sys.argv[1]):
        print("locked", flush=True)
        time.sleep(float(sys.argv[2]))
""")


def _holder(path, seconds):
    p = subprocess.Popen([sys.executable, "-c", HOLDER, str(path), str(seconds)],
                         stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "locked"
    return p


def test_output_written_by_a_live_process_is_refused(packings, tmp_path, capsys):
    out = tmp_path / "r.h5"
    other = _holder(out, 120)
    try:
        rc, _, err = clitools.call(["run", str(packings), "--gamma0", "0.02", *RUN,
                           "--out", str(out)], capsys)
        assert rc == 2, err
        assert str(out) in err and f"process {other.pid}" in err, err
        assert not out.exists()
        # its checkpoint too, under another --out
        rc, _, err = clitools.call(["run", str(packings), "--gamma0", "0.02", *RUN,
                           "--out", str(tmp_path / "b.h5"), "--checkpoint", str(out)],
                          capsys)
        assert rc == 2 and "--checkpoint" in err and str(other.pid) in err, err
    finally:
        other.kill()
        other.wait()


def test_stale_lock_of_a_dead_process_is_taken_over(tmp_path):
    from jamshear.io import lock_path, output_lock

    out = tmp_path / "r.h5"
    dead = _holder(out, 120)
    os.kill(dead.pid, signal.SIGKILL)
    dead.wait()
    assert lock_path(out).read_text().split() == [str(dead.pid)]  # left behind
    with output_lock(out):
        assert lock_path(out).read_text().split() == [str(os.getpid())]
    assert not lock_path(out).exists()


@pytest.mark.slow
def test_two_processes_one_output(packings, tmp_path):
    """Two `jamshear run` processes started together on one --out: one writes the file,
    the other exits 2 at once, naming the file and the writer's PID."""
    out = tmp_path / "r.h5"
    argv = [sys.executable, "-m", "jamshear.cli", "run", str(packings), "--gamma0", "0.02",
            *RUN, "--out", str(out), "--no-cache"]
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    procs = [subprocess.Popen(argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True) for _ in range(2)]
    res = [(p.pid, *p.communicate(timeout=900), p.returncode) for p in procs]
    codes = sorted(r[3] for r in res)
    assert codes == [0, 2], res
    (winner,) = [r for r in res if r[3] == 0]
    (loser,) = [r for r in res if r[3] == 2]
    assert str(out) in loser[2] and f"process {winner[0]}" in loser[2], loser[2]
    with h5py.File(out) as f:
        assert f.attrs["kind"] == "run"


# ------------------------------------------------------------------ provenance


def test_files_record_command_jax_and_device(series, packings):
    import jax

    out, _, _ = series
    for path, kind in ((out, "run"), (packings, "packings")):
        with h5py.File(path) as f:
            assert f.attrs["command"].startswith(f"jamshear {'run' if kind == 'run' else 'prepare'} ")
            assert f.attrs["jax_version"] == jax.__version__
            assert f.attrs["device_kind"] == jax.devices()[0].device_kind
    with h5py.File(out) as f:
        assert "--gamma0 0.01 0.05" in f.attrs["command"]
    from jamshear.io import provenance

    assert "command" not in provenance()  # only the command's own files carry it
