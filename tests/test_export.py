"""jamshear export: frames of a run file as extended XYZ and GSD, checked by reading
them back and inverting the sheared-box map independently."""

import sys

import numpy as np
import pytest

from jamshear.cli import main
from jamshear.io import write_h5

L, N, G0 = 7.0, 6, 0.05


@pytest.fixture()
def run_file(tmp_path):
    rng = np.random.default_rng(3)
    S, C, T = 2, 3, 4
    strobe = rng.uniform(-10, 20, (S, C + 1, N, 2))  # unwrapped: outside [0, L) on purpose
    traj = rng.uniform(-10, 20, (S, T, N, 2))
    theta = 2 * np.pi * np.arange(T) / T
    diam = np.tile(np.r_[np.ones(N // 2), np.full(N // 2, 1 / 1.4)], (S, 1))
    path = tmp_path / "run.h5"
    K, z = 2, np.zeros
    write_h5(path, {"gamma0": np.full(S, G0), "box_size": np.full(S, L), "diameters": diam,
                    "strobe_positions": strobe, "trajectory/positions": traj,
                    "trajectory/theta": theta, "G_storage": z(S), "G_loss": z(S),
                    "G_storage_n": z((S, K)), "G_loss_n": z((S, K)),
                    "fourier/R": strobe[:, -1], "fourier/a": z((S, K, N, 2)),
                    "fourier/b": z((S, K, N, 2)), "N_cc": z(S, int), "phi": np.full(S, 0.5)},
             {"omega": 0.1}, kind="run")
    return path, strobe[1], traj[1], theta


def _read_extxyz(path):
    frames, lines = [], open(path).read().splitlines()
    i = 0
    while i < len(lines):
        n = int(lines[i])
        head = lines[i + 1]
        lat = np.array(head.split('Lattice="')[1].split('"')[0].split(), float).reshape(3, 3)
        body = [ln.split() for ln in lines[i + 2:i + 2 + n]]
        pos = np.array([[float(b[1]), float(b[2])] for b in body])
        rad = np.array([float(b[4]) for b in body])
        frames.append((lat, pos, rad, [b[0] for b in body]))
        i += 2 + n
    return frames


def test_extxyz_frames(run_file, tmp_path):
    path, strobe, traj, theta = run_file
    out = tmp_path / "x.extxyz"
    assert main(["export", str(path), "--format", "extxyz", "--sample", "1",
                 "--out", str(out)]) == 0
    fr = _read_extxyz(out)
    assert len(fr) == len(strobe) + len(traj)
    for (lat, pos, rad, sp), r, gam in zip(
            fr, list(strobe) + list(traj), [0.0] * len(strobe) + list(G0 * np.sin(theta))):
        np.testing.assert_allclose(lat[0], [L, 0, 0])
        np.testing.assert_allclose(lat[1], [gam * L, L, 0], atol=1e-9)
        # invert r = B s: s_y = y/L, s_x = x/L − γ s_y; must equal r̃/L mod 1
        sy = pos[:, 1] / L
        sx = pos[:, 0] / L - gam * sy
        np.testing.assert_allclose(np.stack([sx, sy], -1), np.mod(r / L, 1.0), atol=1e-9)
        assert np.all((sx >= 0) & (sx < 1) & (sy >= 0) & (sy < 1))
        np.testing.assert_allclose(rad, np.r_[np.full(3, 0.5), np.full(3, 0.5 / 1.4)])
        assert sp == ["A"] * 3 + ["B"] * 3


def test_gsd_frames(run_file, tmp_path):
    gsd_hoomd = pytest.importorskip("gsd.hoomd")
    path, strobe, traj, theta = run_file
    out = tmp_path / "x.gsd"
    assert main(["export", str(path), "--format", "gsd", "--sample", "1", "--frames",
                 "trajectory", "--out", str(out)]) == 0
    with gsd_hoomd.open(str(out), "r") as t:
        assert len(t) == len(traj)
        for fr, r, th in zip(t, traj, theta):
            gam = G0 * np.sin(th)
            Lx, Ly, _, xy, _, _ = fr.configuration.box
            assert (Lx, Ly) == pytest.approx((L, L)) and xy == pytest.approx(gam, abs=1e-7)
            p = fr.particles.position.astype(float)
            sy = p[:, 1] / L + 0.5  # HOOMD: origin at the box centre
            sx = p[:, 0] / L - xy * (sy - 0.5) + 0.5
            np.testing.assert_allclose(np.stack([sx, sy], -1), np.mod(r / L, 1.0), atol=1e-5)
            np.testing.assert_allclose(fr.particles.diameter, [1, 1, 1] + [1 / 1.4] * 3,
                                       rtol=1e-6)
            assert list(fr.particles.typeid) == [0, 0, 0, 1, 1, 1]


def test_gsd_missing_gives_clear_error(run_file, tmp_path, monkeypatch, capsys):
    path = run_file[0]
    monkeypatch.setitem(sys.modules, "gsd", None)
    monkeypatch.setitem(sys.modules, "gsd.hoomd", None)
    assert main(["export", str(path), "--format", "gsd", "--out", str(tmp_path / "y.gsd")]) == 2
    err = capsys.readouterr().err
    assert "pip install gsd" in err and "extxyz" in err
    assert not (tmp_path / "y.gsd").exists()


def test_bad_sample(run_file, capsys):
    assert main(["export", str(run_file[0]), "--sample", "5"]) == 2
    assert "sample=5" in capsys.readouterr().err


def test_all_samples_in_one_call(run_file, tmp_path, capsys):
    """Without --sample every sample gets its own file, named by its index."""
    path, strobe1, traj1, _ = run_file
    out = tmp_path / "all.extxyz"
    assert main(["export", str(path), "--out", str(out)]) == 0
    for s in (0, 1):
        fr = _read_extxyz(tmp_path / f"all.{s}.extxyz")
        assert len(fr) == len(strobe1) + len(traj1)
    # sample 1's first strobe frame is the one the fixture returned
    lat, pos, _, _ = _read_extxyz(tmp_path / "all.1.extxyz")[0]
    np.testing.assert_allclose(pos / L, np.mod(strobe1[0] / L, 1.0), atol=1e-9)
    assert main(["export", str(path), "--sample", "0", "1", "--out",
                 str(tmp_path / "p{sample}.extxyz")]) == 0
    assert (tmp_path / "p0.extxyz").exists() and (tmp_path / "p1.extxyz").exists()
