"""Fault injection on the real command line (issue 9 §2–4; docs/robustness.md).

Tiny runs (N = 32, 2 packings from `jamshear prepare`, ω = 0.5: 252 steps per cycle,
3 cycles, 20-step chunks, a checkpoint after every chunk) are interrupted by signals,
SIGKILL, a full disk, a failing writer and a blow-up; every resumed run must equal an
uninterrupted one bit for bit, dataset by dataset. Process-level faults run the CLI in
subprocesses (marked slow); the rest run it in-process.
"""

import errno
import hashlib
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import jax.numpy as jnp
import numpy as np
import pytest

import clitools
from jamshear import cli
from jamshear import oscillatory as R
from jamshear.io import (load_checkpoint, packing_hash, read_packings, stale_temporaries,
                         write_h5, write_packings)

# Euler: faults, checkpoints and signals of the engine; at ω = 0.5 Euler is the cheaper
ARGS = ["--gamma0", "0.05", "--omega", "0.5", "--cycles", "3", "--chunk-steps", "20",
        "--checkpoint-interval", "0", "--record-phases", "8", "--quiet", "--integrator", "euler"]


def _cli(argv, capsys):
    rc, _, err = clitools.call(argv, capsys)
    return rc, err


def _run(pk, out, capsys, *extra):
    return _cli(["run", str(pk), *ARGS, "--out", str(out), *extra], capsys)


def assert_same_run(a, b):
    """Every dataset byte-identical (NaN included) and every attribute equal."""
    with h5py.File(a, "r") as fa, h5py.File(b, "r") as fb:
        names = []
        fa.visititems(lambda n, o: names.append(n) if isinstance(o, h5py.Dataset) else None)
        other = []
        fb.visititems(lambda n, o: other.append(n) if isinstance(o, h5py.Dataset) else None)
        assert sorted(names) == sorted(other)
        differ = []
        for n in names:
            x, y = fa[n][()], fb[n][()]
            assert x.dtype == y.dtype and x.shape == y.shape, n
            if np.asarray(x).tobytes() != np.asarray(y).tobytes():
                differ.append(n)
        assert differ == [], f"datasets differ: {differ}"
        # every attribute but the command line, which a resumed run records as typed
        assert ({k: str(v) for k, v in fa.attrs.items() if k != "command"}
                == {k: str(v) for k, v in fb.attrs.items() if k != "command"})
    return len(names)


def _no_leftovers(*paths):
    for p in paths:
        assert stale_temporaries(p) == [], stale_temporaries(p)


@pytest.fixture(scope="module")
def packings(packings_n32_file, tmp_path_factory):
    """`jamshear prepare --n 32 --phi 0.87 --samples 2 --seed 3` (prepared once per session:
    tests/conftest.py), this module's copy."""
    return Path(shutil.copy2(packings_n32_file, tmp_path_factory.mktemp("pk") / "pk.h5"))


@pytest.fixture(scope="module")
def baseline(packings, tmp_path_factory):
    out = tmp_path_factory.mktemp("base") / "run.h5"
    assert cli.main(["run", str(packings), *ARGS, "--out", str(out)]) == 0
    assert not os.path.exists(str(out) + ".ckpt")  # removed after success
    return out


@pytest.fixture(scope="module")
def interrupted(packings, tmp_path_factory):
    """A checkpoint written by SIGTERM after the 5th chunk (in-process, deterministic:
    the signal is sent from inside the 5th checkpoint write)."""
    d = tmp_path_factory.mktemp("term")
    out = d / "run.h5"
    real, calls = R.save_checkpoint, []

    def save_then_signal(*a, **k):
        real(*a, **k)
        calls.append(1)
        if len(calls) == 5:
            os.kill(os.getpid(), signal.SIGTERM)

    mp = pytest.MonkeyPatch()
    mp.setattr(R, "save_checkpoint", save_then_signal)
    try:
        try:
            rc = cli.main(["run", str(packings), *ARGS, "--out", str(out)])
        finally:
            mp.undo()
    except SystemExit as e:  # pragma: no cover - would be a bug
        rc = e.code
    ckpt = d / "run.h5.ckpt"
    keep = d / "saved.ckpt"
    shutil.copyfile(ckpt, keep)
    return {"rc": rc, "out": out, "ckpt": ckpt, "copy": keep, "saves": len(calls)}


def test_run_records_packing_content_hash(baseline, packings):
    pk, _ = read_packings(packings)
    with h5py.File(baseline, "r") as f:
        recorded = f.attrs["packing_hash"]
        assert f.attrs["schema_version"] == 1 and f.attrs["kind"] == "run"
    h = hashlib.sha256()  # independent: SHA-256 of the four arrays, float64, in order
    for a in (pk.positions, pk.diameters, pk.box_size, pk.phi):
        h.update(np.ascontiguousarray(a, np.float64).tobytes())
    assert recorded == h.hexdigest() == packing_hash(pk)
    moved = pk._replace(positions=pk.positions + np.where(np.arange(64) == 5, 1e-15, 0)
                        .reshape(1, 32, 2))
    assert packing_hash(moved) != recorded  # one coordinate, one ulp-scale change


def test_sigterm_checkpoints_exits_cleanly_and_resume_is_bit_identical(
        interrupted, packings, baseline, capsys):
    assert interrupted["rc"] == 128 + signal.SIGTERM
    assert interrupted["saves"] == 6  # the 5 regular ones, then the one on SIGTERM
    assert not interrupted["out"].exists()
    _, meta = load_checkpoint(interrupted["ckpt"])
    assert (meta["cycle"], meta["offset"]) == (0, 120)  # 6 chunks of 20 steps
    rc, err = _run(packings, interrupted["out"], capsys, "--resume")
    assert rc == 0, err
    assert assert_same_run(interrupted["out"], baseline) > 30  # datasets compared
    assert not interrupted["ckpt"].exists()
    _no_leftovers(interrupted["out"], interrupted["ckpt"])


def test_resume_against_other_packings_or_parameters_is_refused(
        interrupted, packings, tmp_path, capsys):
    ckpt = tmp_path / "c.ckpt"
    pk, attrs = read_packings(packings)
    other = tmp_path / "other.h5"
    pk.positions[1, 7, 0] += 1e-9
    write_packings(other, pk, {}, attrs)
    cases = [
        (other, [], ["--resume", "c.ckpt", "other.h5", "other packings"]),
        (packings, ["--samples", "1"], ["c.ckpt", "other packings", "samples 1"]),
        (packings, ["--omega", "0.4"], ["c.ckpt", "parameters differ", "omega"]),
        (packings, ["--cycles", "4"], ["c.ckpt", "parameters differ", "cycles"]),
    ]
    for pk_file, extra, needles in cases:
        shutil.copyfile(interrupted["copy"], ckpt)
        before = ckpt.read_bytes()
        rc, err = _run(pk_file, tmp_path / "r.h5", capsys, *extra,
                       "--checkpoint", str(ckpt), "--resume")
        assert rc == 2, err
        assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
        for needle in needles:
            assert needle in err, (needle, err)
        assert ckpt.read_bytes() == before  # the checkpoint is untouched
        assert not (tmp_path / "r.h5").exists()


def test_checkpoint_write_fails_mid_write(packings, baseline, tmp_path, capsys, monkeypatch):
    """A full disk on the 4th checkpoint: reported (exit 1, one line), the 3rd checkpoint
    is intact, no temporary file is left, and resuming from it finishes bit-identical."""
    out, ckpt = tmp_path / "run.h5", tmp_path / "run.h5.ckpt"
    real_savez, calls, seen = np.savez, [], {}

    def savez_full_disk(f, **payload):
        calls.append(1)
        if len(calls) == 4:
            seen["before"] = ckpt.read_bytes()
            f.write(b"PK\x03\x04 half a zip")
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real_savez(f, **payload)

    monkeypatch.setattr(np, "savez", savez_full_disk)
    rc, err = _run(packings, out, capsys)
    monkeypatch.undo()
    assert rc == 1, err
    assert "No space left on device" in err and "Traceback" not in err
    assert ckpt.read_bytes() == seen["before"]
    assert load_checkpoint(ckpt)[1]["offset"] == 60
    assert not out.exists()
    _no_leftovers(out, ckpt)
    rc, err = _run(packings, out, capsys, "--resume")
    assert rc == 0, err
    assert_same_run(out, baseline)


def test_blow_up_mid_run_keeps_last_good_checkpoint(packings, tmp_path, capsys, monkeypatch):
    """The chunk's finite flag is False on the 7th chunk: exit 3 with a message, the
    checkpoint of the 6th chunk is kept (finite), no run file is written."""
    out, ckpt = tmp_path / "run.h5", tmp_path / "run.h5.ckpt"
    real_make, count, saved = R._make_chunk, [], {}

    def make_poisoned(*a, **k):
        f = real_make(*a, **k)

        def chunk(state, acc, system, nsteps):
            state, acc, finite, overflow = f(state, acc, system, nsteps)
            count.append(1)
            if len(count) == 7:
                state = state._replace(s=state.s * jnp.nan)
                finite = jnp.all(jnp.isfinite(state.s))
            return state, acc, finite, overflow
        return chunk

    real_save = R.save_checkpoint

    def save(*a, **k):
        real_save(*a, **k)
        saved["bytes"] = ckpt.read_bytes()

    monkeypatch.setattr(R, "_make_chunk", make_poisoned)
    monkeypatch.setattr(R, "save_checkpoint", save)
    rc, err = _run(packings, out, capsys)
    assert rc == 3, err
    assert "non-finite" in err and "last good checkpoint is kept" in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert ckpt.read_bytes() == saved["bytes"]
    arrays, meta = load_checkpoint(ckpt)
    assert (meta["cycle"], meta["offset"]) == (0, 120)
    assert np.all(np.isfinite(arrays["state/s"]))
    assert not out.exists()


def test_coincident_disks_stop_the_run(packings, tmp_path, capsys):
    """Two disks on the same spot: the force is NaN at the first step; the in-loop flag
    stops the run (exit 3, message, no traceback, no run file)."""
    pk, attrs = read_packings(packings)
    pk.positions[0, 1] = pk.positions[0, 0]
    bad = tmp_path / "bad.h5"
    write_packings(bad, pk, {}, attrs)
    out = tmp_path / "run.h5"
    rc, err = _run(bad, out, capsys)
    assert rc == 3, err
    assert "non-finite" in err and "Traceback" not in err
    assert not out.exists()


def _damage(kind, src, dst):
    data = src.read_bytes()
    if kind == "missing":
        return
    if kind == "empty":
        dst.write_bytes(b"")
    elif kind == "truncated":
        dst.write_bytes(data[: len(data) // 2])
    elif kind == "garbage":
        dst.write_bytes(np.random.default_rng(1).bytes(len(data)))
    elif kind == "bit-rot":  # header intact, one data block damaged
        with h5py.File(src, "r") as f:
            off = f["positions"].id.get_chunk_info(0).byte_offset
        b = bytearray(data)
        b[off + 16] ^= 0xFF
        dst.write_bytes(bytes(b))
    elif kind in ("version", "kind", "foreign"):
        shutil.copyfile(src, dst)
        with h5py.File(dst, "a") as f:
            if kind == "version":
                f.attrs["schema_version"] = 99
            elif kind == "kind":
                f.attrs["kind"] = "run"
            else:
                del f.attrs["schema_version"]
    elif kind == "directory":
        dst.mkdir()


DAMAGE = {
    "missing": "file not found", "empty": "truncated or corrupt",
    "truncated": "truncated or corrupt", "garbage": "truncated or corrupt",
    "bit-rot": "truncated or corrupt", "version": "schema_version=99",
    "kind": "is a run file, expected packings", "foreign": "not a jamshear file",
    "directory": "truncated or corrupt",
}


@pytest.mark.parametrize("kind", list(DAMAGE))
@pytest.mark.parametrize("command", ["run", "linear"])
def test_damaged_packing_file(kind, command, packings, tmp_path, capsys):
    bad = tmp_path / "damaged.h5"
    _damage(kind, packings, bad)
    argv = [command, str(bad)] + (ARGS + ["--out", str(tmp_path / "r.h5")]
                                  if command == "run" else [])
    rc, err = _cli(argv, capsys)
    assert rc == 2, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert str(bad) in err and DAMAGE[kind] in err, err
    assert not (tmp_path / "r.h5").exists()


@pytest.mark.parametrize("kind", ["empty", "truncated", "garbage", "bit-rot"])
def test_damaged_checkpoint(kind, interrupted, packings, tmp_path, capsys):
    ckpt = tmp_path / "c.ckpt"
    data = interrupted["copy"].read_bytes()
    b = bytearray({"empty": b"", "truncated": data[: len(data) // 2],
                   "garbage": np.random.default_rng(2).bytes(len(data)),
                   "bit-rot": data}[kind])
    if kind == "bit-rot":
        b[len(b) // 3] ^= 0xFF  # inside a member: the zip CRC catches it
    ckpt.write_bytes(bytes(b))
    rc, err = _cli(["run", str(packings), *ARGS, "--out", str(tmp_path / "r.h5"),
                    "--checkpoint", str(ckpt), "--resume"], capsys)
    assert rc == 2, err
    assert str(ckpt) in err and "Traceback" not in err, err
    assert not (tmp_path / "r.h5").exists()


@pytest.fixture
def tiny_tmpfs(tmp_path):
    mnt = tmp_path / "tmpfs"
    mnt.mkdir()
    proc = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=16k", "tmpfs", str(mnt)],
                          capture_output=True)
    if proc.returncode:
        pytest.skip(f"cannot mount a tmpfs here: {proc.stderr.decode().strip()}")
    yield mnt
    subprocess.run(["umount", "-l", str(mnt)], check=False)


def test_full_disk_on_output_keeps_previous_file_and_checkpoint(
        packings, baseline, tiny_tmpfs, tmp_path, capsys):
    """--out on a 16 KiB tmpfs that holds an earlier version: the write fails (exit 1,
    one line), the earlier file is intact, nothing else is left there, and the kept
    checkpoint finishes the job elsewhere, bit-identical."""
    out = tiny_tmpfs / "run.h5"
    write_h5(out, {"G_storage": np.arange(3.0)}, {}, kind="run")
    previous = out.read_bytes()
    ckpt = tmp_path / "run.ckpt"
    rc, err = _run(packings, out, capsys, "--checkpoint", str(ckpt), "--overwrite")
    assert rc == 1, err
    assert "No space left on device" in err and "Traceback" not in err, err
    assert out.read_bytes() == previous
    assert sorted(p.name for p in tiny_tmpfs.iterdir()) == ["run.h5"]
    assert load_checkpoint(ckpt)[1]["cycle"] == 3  # the final checkpoint survived
    elsewhere = tmp_path / "run.h5"
    rc, err = _run(packings, elsewhere, capsys, "--checkpoint", str(ckpt), "--resume")
    assert rc == 0, err
    assert_same_run(elsewhere, baseline)


@pytest.mark.slow
def test_pair_capacity_overflow_is_reallocated(packings, baseline, tmp_path, capsys,
                                               monkeypatch):
    """Start with 64 pair slots per sample (~80 are needed): every overflow is detected
    in the loop and the chunk redone with more; results equal the default run."""
    real = R.run
    monkeypatch.setattr(R, "run", lambda *a, **k: real(*a, capacity=64, **k))
    out = tmp_path / "run.h5"
    rc, err = _run(packings, out, capsys)
    assert rc == 0, err
    with h5py.File(out, "r") as f, h5py.File(baseline, "r") as g:
        assert f.attrs["pair_capacity"] > 64
        for name in ("G_storage_n", "G_loss_n", "final_positions", "N_cc", "dr"):
            np.testing.assert_allclose(f[name][()], g[name][()], rtol=1e-12, atol=1e-15,
                                       err_msg=name)


# ------------------------------------------------------------- real processes (slow)

def _env(cache):
    env = dict(os.environ, JAX_COMPILATION_CACHE_DIR=str(cache),
               JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0",
               JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES="-1")
    return env


PROC_ARGS = [*ARGS, "--cycles", "30"]  # long enough (seconds) for a signal to land mid-run


_STARTED: list = []


@pytest.fixture(autouse=True)
def _reap():
    """A failing test must not leave a run process behind."""
    yield
    while _STARTED:
        p = _STARTED.pop()
        if p.poll() is None:
            p.kill()
            p.communicate()


def _start(pk, out, env, *extra):
    _STARTED.append(_start_process(pk, out, env, *extra))
    return _STARTED[-1]


def _start_process(pk, out, env, *extra):
    return subprocess.Popen([sys.executable, "-m", "jamshear.cli", "run", str(pk), *PROC_ARGS,
                             "--out", str(out), *extra], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _wait_for(path, proc, timeout=300):
    t0 = time.time()
    while not path.exists():
        if proc.poll() is not None and not path.exists():
            raise AssertionError(f"exited before {path} appeared: {proc.communicate()}")
        if time.time() - t0 > timeout:
            raise AssertionError(f"no {path} after {timeout} s")
        time.sleep(0.02)


@pytest.fixture(scope="module")
def proc_baseline(packings, tmp_path_factory):
    """An uninterrupted run in a subprocess; fills the compilation cache the others use,
    and times the stepping part (first checkpoint → run file) to place the kills."""
    d = tmp_path_factory.mktemp("proc")
    out, cache = d / "base.h5", d / "jax-cache"
    p = _start(packings, out, _env(cache))
    _wait_for(d / "base.h5.ckpt", p)
    t0 = time.time()
    _wait_for(out, p)
    stepping = time.time() - t0
    _, err = p.communicate(timeout=600)
    assert p.returncode == 0, err
    return {"out": out, "cache": cache, "stepping": stepping}


@pytest.mark.slow
def test_kill_9_at_random_points_then_resume_is_bit_identical(
        proc_baseline, packings, tmp_path):
    env, out = _env(proc_baseline["cache"]), tmp_path / "run.h5"
    ckpt = tmp_path / "run.h5.ckpt"
    total = 30 * 252
    targets = np.sort(np.random.default_rng(9).uniform(0.05, 0.9, 3)) * total
    kills, positions = 0, []

    def progress():
        try:
            meta = load_checkpoint(ckpt)[1]
        except Exception:  # not there yet (being replaced is atomic: never half-read)
            return -1
        return meta["cycle"] * 252 + meta["offset"]

    for attempt, target in enumerate(targets):
        p = _start(packings, out, env, *(["--resume"] if attempt else []))
        while progress() < target and p.poll() is None:
            time.sleep(0.01)
        p.kill()  # SIGKILL at a random step: no handler runs, no cleanup
        p.communicate()
        if p.returncode != -signal.SIGKILL or out.exists():
            break
        kills += 1
        positions.append(progress())  # the checkpoint is whole after every kill
        assert positions[-1] >= target
    assert kills >= 2, f"only {kills} kills landed before the run ended"
    if not out.exists():
        p = _start(packings, out, env, "--resume")
        _, err = p.communicate(timeout=600)
        assert p.returncode == 0, err
    assert_same_run(out, proc_baseline["out"])
    print("killed after checkpoints at steps", positions, "of", total)
    assert not ckpt.exists()
    _no_leftovers(out, ckpt)


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_to_process_checkpoints_and_resume_is_bit_identical(
        sig, proc_baseline, packings, tmp_path):
    env, out = _env(proc_baseline["cache"]), tmp_path / "run.h5"
    ckpt = tmp_path / "run.h5.ckpt"
    p = _start(packings, out, env)
    _wait_for(ckpt, p)
    # Signal as soon as the first checkpoint exists: the loop is running then, with ~all
    # of the 30 cycles ahead. (A delay scaled by the baseline's wall time was flaky: the
    # baseline also compiles the measured-cycle functions, so later runs are faster and
    # one had finished before the signal arrived.)
    assert p.poll() is None, "the run finished before it could be signalled"
    p.send_signal(sig)
    _, err = p.communicate(timeout=300)
    assert p.returncode == 128 + sig, err
    assert f"stopped by signal {int(sig)}" in err and "Traceback" not in err, err
    assert "--resume" in err
    assert ckpt.exists() and not out.exists()
    print("interrupted at", {k: v for k, v in load_checkpoint(ckpt)[1].items()
                             if k in ("cycle", "offset")})
    p = _start(packings, out, env, "--resume")
    _, err = p.communicate(timeout=600)
    assert p.returncode == 0, err
    assert_same_run(out, proc_baseline["out"])


# ------------------------------------------------------------- GSD frames across a resume


def _frames(stem):
    """Every frame of every sample file ``stem.s*.gsd`` as comparable arrays."""
    gsd_hoomd = pytest.importorskip("gsd.hoomd")
    out = []
    for p in sorted(stem.parent.glob(stem.name + ".s*.gsd")):
        with gsd_hoomd.open(str(p)) as t:
            out.append([(int(f.configuration.step), np.asarray(f.configuration.box),
                         f.particles.position.copy(), f.particles.diameter.copy(),
                         f.particles.typeid.copy(), f.log["jamshear/gamma"].copy())
                        for f in t])
    return out


def _same_frames(a, b):
    assert len(a) == len(b) and len(a) > 0
    for fa, fb in zip(a, b):
        assert [f[0] for f in fa] == [f[0] for f in fb]
        for x, y in zip(fa, fb):
            for u, v in zip(x[1:], y[1:]):
                assert np.asarray(u).tobytes() == np.asarray(v).tobytes()


def test_gsd_dump_survives_a_kill_and_resume(packings, baseline, tmp_path, capsys):
    """A run with --dump every 3 phases equals the run without it (the extra chunk ends
    change no number). Killed after its 9th checkpoint but resumed from its 4th (as a
    SIGKILL between checkpoints leaves things: frames on disk past the checkpoint), the
    resumed run drops those frames and ends with the same GSD files, frame by frame, and
    the same run file as an uninterrupted run."""
    dump = ["--dump-every", "3", "--dump-unit", "phases"]
    full = tmp_path / "full.h5"
    rc, err = _run(packings, full, capsys, "--dump", str(tmp_path / "full.gsd"), *dump)
    assert rc == 0, err
    assert_same_run(full, baseline)
    want = _frames(tmp_path / "full")

    out = tmp_path / "cut.h5"
    ckpt = tmp_path / "cut.h5.ckpt"
    early = tmp_path / "early.ckpt"
    real, calls = R.save_checkpoint, []

    def save(*a, **k):
        real(*a, **k)
        calls.append(1)
        if len(calls) == 4:
            shutil.copyfile(ckpt, early)
        if len(calls) == 9:
            os.kill(os.getpid(), signal.SIGTERM)

    mp = pytest.MonkeyPatch()
    mp.setattr(R, "save_checkpoint", save)
    try:
        rc, err = _run(packings, out, capsys, "--dump", str(tmp_path / "cut.gsd"), *dump)
    finally:
        mp.undo()
    assert rc == 128 + signal.SIGTERM, err
    meta = load_checkpoint(early)[1]
    n_step = 252  # ω = 0.5, Δt = 0.05: round(2π/(ω Δt))
    step = meta["cycle"] * n_step + meta["offset"]
    cut = _frames(tmp_path / "cut")
    assert max(f[0] for f in cut[0]) > step  # frames past the checkpoint we resume from
    shutil.copyfile(early, ckpt)
    rc, err = _run(packings, out, capsys, "--dump", str(tmp_path / "cut.gsd"), *dump,
                   "--resume")
    assert rc == 0, err
    assert_same_run(out, baseline)
    _same_frames(_frames(tmp_path / "cut"), want)
