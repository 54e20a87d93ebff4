"""Sweeps, parts, merging, host-device sharding and jax.distributed on localhost."""

import os
import socket
import subprocess
import sys
import textwrap

import h5py
import numpy as np
import pytest

from jamshear import sweep as SW
from jamshear.checks import ParameterError
from jamshear.cli import main

TOML = """
[sweep]
n = 32
phi = [0.87]
gamma0 = [0.002, 0.02]
omega = [0.5]
samples = 2
cycles = 2
batch_size = 3
record_phases = 16
integrator = "euler"  # the sweep machinery is tested; at ω = 0.5 Euler is the cheaper
"""


def _compare(a_path, b_path, keys=("G_storage_n", "G_loss_n", "fourier/a", "fourier/R", "dr",
                                   "strobe_positions", "N_cc", "gamma0")):
    with h5py.File(a_path) as a, h5py.File(b_path) as b:
        for k in keys:
            np.testing.assert_array_equal(a[k][()], b[k][()], err_msg=k)


@pytest.fixture(scope="module")
def one_process(tmp_path_factory):
    root = tmp_path_factory.mktemp("sweep")
    (root / "cfg.toml").write_text(TOML)
    assert main(["sweep", str(root / "cfg.toml"), "--out", str(root / "one"), "--quiet"]) == 0
    return root


def test_sweep_layout_and_merge(one_process):
    root = one_process / "one"
    merged = root / "omega_0.5.h5"
    assert merged.exists()
    with h5py.File(merged) as f:
        assert f["G_storage"].shape == (4,)
        np.testing.assert_array_equal(f["gamma0"][()], [0.002, 0.002, 0.02, 0.02])
        np.testing.assert_array_equal(f["sample_index"][()], [0, 1, 0, 1])
    # two batches (batch_size 3 for 4 combinations)
    assert sorted(p.name for p in (root / "runs").glob("*.h5")) == [
        "omega_0.5_batch_000.h5", "omega_0.5_batch_001.h5"]


def test_parts_rerun_alone_equal_one_process(one_process):
    """Each part can be run by itself (e.g. after a lost process); the merge is the same."""
    root = one_process
    import shutil

    shutil.copytree(root / "one" / "packings", root / "parts" / "packings")
    for part in (1, 0):
        assert main(["sweep", str(root / "cfg.toml"), "--out", str(root / "parts"),
                     "--part", str(part), "--parts", "2", "--quiet"]) == 0
    _compare(root / "one" / "omega_0.5.h5", root / "parts" / "omega_0.5.h5")


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_two_processes_on_localhost_equal_one_process(one_process):
    root = one_process
    import shutil

    shutil.copytree(root / "one" / "packings", root / "dist" / "packings")
    port = _free_port()
    cmd = [sys.executable, "-m", "jamshear.cli", "sweep", str(root / "cfg.toml"), "--out",
           str(root / "dist"), "--quiet", "--distributed", "--coordinator",
           f"127.0.0.1:{port}", "--num-processes", "2", "--process-id"]
    procs = [subprocess.Popen(cmd + [str(i)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                              text=True) for i in (0, 1)]
    outs = [p.communicate(timeout=600)[0] for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outs
    assert "part 1/2" in outs[1]
    _compare(root / "one" / "omega_0.5.h5", root / "dist" / "omega_0.5.h5")


def test_run_on_two_host_devices_equals_one_device(tmp_path, one_process):
    """The same `jamshear run` command with 2 XLA host devices (batch of 3 padded to 4 and
    sharded) gives the 1-device numbers (bit-identical here; the issue asks ≤ 1e-10).
    The 1-device run is this process's own (JAX's single CPU device here, as in
    test_cpu_devices_refused_once_jax_runs_with_another_count; its programs are compiled
    already by the sweep of `one_process`); 2 devices need a fresh process."""
    pk = one_process / "one" / "packings" / "phi_0.8700.h5"
    argv = ["run", str(pk), "--gamma0", "0.02", "--omega", "0.5", "--cycles", "2",
            "--record-phases", "16", "--quiet", "--integrator", "euler", "--out"]
    script = textwrap.dedent(f"""
        import sys
        from jamshear.cli import main
        sys.exit(main(sys.argv[2:] + {argv!r} + [sys.argv[1]]))
    """)
    outs = {1: tmp_path / "dev1.h5", 2: tmp_path / "dev2.h5"}
    assert main(argv + [str(outs[1])]) == 0
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    # 2 devices through the command line's own --cpu-devices
    r = subprocess.run([sys.executable, "-c", script, str(outs[2]), "--cpu-devices", "2"],
                       env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    for n_dev, out in outs.items():
        with h5py.File(out) as f:
            assert f.attrs["devices"] == n_dev
    with h5py.File(outs[1]) as a, h5py.File(outs[2]) as b:
        for k in ("G_storage", "G_loss", "G_storage_n", "G_loss_n"):
            np.testing.assert_allclose(b[k][()], a[k][()], rtol=1e-10, atol=0)


def test_a_batch_smaller_than_the_devices_is_not_padded():
    """On 2 host devices one sample runs on one device (padding it with a copy of itself
    took 16 % longer at N = 1000), three on both (padded to four); the numbers are the
    one-device ones either way."""
    script = textwrap.dedent("""
        import jax, numpy as np
        jax.config.update("jax_enable_x64", True)
        from jamshear import oscillatory as R
        from jamshear.io import Packings
        n = 32
        rng = np.random.default_rng(0)
        d = np.r_[np.ones(n // 2), np.full(n // 2, 1 / 1.4)]
        L = float(np.sqrt(np.sum(np.pi * d**2 / 4) / 0.8))
        pos = rng.uniform(0, L, (3, n, 2))
        for S in (1, 3):
            pk = Packings(pos[:S], np.tile(d, (S, 1)), np.full(S, L), np.full(S, 0.8))
            cfg = R.make_config([0.01] * S, 0.5, samples=S, cycles=1, dt=0.01,
                                record_cycles=0, integrator="euler")
            res = R.run(pk, cfg, progress=False)
            one = R.run(pk, cfg, progress=False, devices=jax.devices()[:1])
            same = np.array_equal(res.data["G_storage_n"], one.data["G_storage_n"])
            print("S", S, int(res.attrs["devices"]), same)
    """)
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2")
    r = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split()[-8:] == ["S", "1", "1", "True", "S", "3", "2", "True"], r.stdout


def test_sharded_chunk_compiles_once():
    """On 2 host devices a chunk is compiled once, not again when it is next called with
    the previous call's sharded outputs (it was, ~1.5 s per run at N = 1000). The RKC
    chunk of the measured last cycle and of the others is one program too (``measure``
    is an argument, as on one device): a second program was ~4 s of a cold
    ``jamshear run`` at N = 1000."""
    script = textwrap.dedent("""
        import jax, jax.numpy as jnp, numpy as np
        jax.config.update("jax_enable_x64", True)
        from jamshear import accumulate as A, engine as EN, oscillatory as R
        from jamshear.dynamics.overdamped import ListParams, System
        n, b = 32, 4
        rng = np.random.default_rng(0)
        d = np.tile(np.r_[np.ones(n // 2), np.full(n // 2, 1 / 1.4)], (b, 1))
        L = np.sqrt(np.sum(np.pi * d**2 / 4, -1) / 0.8)
        s = jnp.asarray(rng.uniform(0, 1, (b, n, 2)))
        lp = ListParams(1.0, 0.3, 512)
        system = System(jnp.asarray(L), jnp.asarray(d), jnp.full(b, 0.01), jnp.ones(b),
                        jnp.ones(b))
        for integ in ("euler", "rkc"):
            cfg = R.make_config(0.01, 0.5, samples=b, cycles=2, dt=0.01, integrator=integ)
            state = EN.chunk_stepper(40, 0.01, lp, cfg).init(s, system)
            acc = A.init(b, n, 512, cfg.K)
            plain = R._make_chunk(40, 0.01, lp, cfg, False, R.batch_mesh())
            out = plain(state, acc, system, 3)
            if integ == "rkc":
                measured = R._make_chunk(40, 0.01, lp, cfg, True, R.batch_mesh())
                out = measured(out[0], out[1], system, 5)
                print("shared", measured.compiled["f"] is plain.compiled["f"])
            out = plain(out[0], out[1], system, 5)
            jax.block_until_ready(out)
            print(integ, plain.compiled["f"]._cache_size(), len(jax.devices()))
    """)
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2")
    r = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split()[-8:] == ["euler", "1", "2", "shared", "True", "rkc", "1", "2"], \
        r.stdout


def test_cpu_devices_refused_once_jax_runs_with_another_count(capsys):
    import jax

    jax.devices()  # this process has started JAX with its default single CPU device
    assert main(["--cpu-devices", "3", "demo"]) == 2
    assert "cpu_devices=3: JAX already started with 1 CPU device" in capsys.readouterr().err
    assert main(["--cpu-devices", "0", "demo"]) == 2
    assert "cpu_devices=0 is outside [1, 1024]" in capsys.readouterr().err


@pytest.mark.parametrize("body, match", [
    ("n = 32\nphi=[0.87]\ngamma0=[0.01]\nomega=[0.5]\nsampels = 2", "unknown key"),
    ("phi=[0.87]\ngamma0=[0.01]\nomega=[0.5]", "missing key"),
    ("n = 33\nphi=[0.87]\ngamma0=[0.01]\nomega=[0.5]", "N=33"),
    ("n = 32\nphi=[1.2]\ngamma0=[0.01]\nomega=[0.5]", "phi=1.2"),
    ("n = 32\nphi=[0.87]\ngamma0=[0.9]\nomega=[0.5]", "gamma0=0.9"),
    ("n = 32\nphi=[0.87]\ngamma0=[0.01]\nomega=[0]", "omega=0"),
    ("n = 32\nphi=[0.87]\ngamma0=[0.01]\nomega=[0.5]\ncycles = 'x'", "cycles"),
    ("n = 32\nphi=[0.87]\ngamma0=[]\nomega=[0.5]", "gamma0"),
])
def test_bad_sweep_files(tmp_path, body, match):
    path = tmp_path / "bad.toml"
    path.write_text("[sweep]\n" + body + "\n")
    with pytest.raises(ParameterError, match=match):
        SW.load_config(path)


def test_bad_sweep_file_cli_exit_code(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text("[sweep\nn=")
    assert main(["sweep", str(path), "--out", str(tmp_path / "o")]) == 2
    assert "not valid TOML" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_task_split_covers_everything_once():
    cfg = SW.parse_config({"n": 32, "phi": [0.87, 0.86], "gamma0": [1e-3, 1e-2, 2e-2],
                           "omega": [1e-2, 1e-3], "samples": 3, "batch_size": 5})
    tasks = SW.run_tasks(cfg)
    members = [m for t in tasks for m in t.members]
    assert len(members) == 2 * 3 * 3 * 2
    assert all(len(t.members) <= 5 for t in tasks)
    parts = [[t for i, t in enumerate(tasks) if SW.mine(i, p, 3)] for p in range(3)]
    assert sum(len(p) for p in parts) == len(tasks)
