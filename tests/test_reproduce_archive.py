"""Archive copies of reproduce runs (jamshear.reproduce.archive, results/README.md): a
copy keeps every dataset and attribute, and the recorded trajectories of the particles
the figures draw, bit for bit; everything else of ``trajectory/positions`` is NaN."""

import h5py
import numpy as np
import pytest

import jamshear
from jamshear.reproduce import archive as AR


def test_archive_keeps_what_the_figures_draw(packings_n32_file, tmp_path):
    jamshear.enable_x64()
    pk, _ = jamshear.read_packings(packings_n32_file)
    cfg = jamshear.make_config([0.01, 0.05], 0.5, samples=2, cycles=3, integrator="euler",
                               record_phases=16)
    src, dst = tmp_path / "run.h5", tmp_path / "archive" / "run.h5"
    jamshear.write_run(src, jamshear.run(pk, cfg, progress=False))
    out = AR.archive_run(src, dst)
    full, arch = jamshear.read_run(src), jamshear.read_run(dst)

    # the rule, recomputed here from the figures' definitions
    a, b, st = full.fourier_a, full.fourier_b, full.strobe_positions
    for s in range(2):
        want = {int(np.argmax(np.linalg.norm(a[s, 1], axis=-1)
                              + np.linalg.norm(b[s, 1], axis=-1))),
                int(np.argmax(np.linalg.norm(a[s, 0], axis=-1))),
                int(np.argmax(np.linalg.norm(st[s, -1] - st[s, -2], axis=-1)))}
        assert set(out["kept"][s].tolist()) == want
        tr_f, tr_a = full.trajectory_positions[s], arch.trajectory_positions[s]
        for p in range(tr_f.shape[1]):
            if p in want:
                np.testing.assert_array_equal(tr_a[:, p], tr_f[:, p])
            else:
                assert np.all(np.isnan(tr_a[:, p]))

    with h5py.File(src) as f, h5py.File(dst) as g:
        names = []
        f.visititems(lambda n, o: names.append(n) if isinstance(o, h5py.Dataset) else None)
        for n in names:
            assert dict(g[n].attrs).keys() >= dict(f[n].attrs).keys(), n
            if n != AR.TRAJ:
                np.testing.assert_array_equal(g[n][()], f[n][()], err_msg=n)
        assert {k: str(v) for k, v in f.attrs.items()}.items() <= \
            {k: str(v) for k, v in g.attrs.items()}.items()
        assert "archived" in g[AR.TRAJ].attrs and g.attrs["archived_from"] == str(src)


def test_publish_report_renames_images_and_their_links(tmp_path):
    from jamshear.reproduce.archive import publish_report

    out, dest = tmp_path / "out", tmp_path / "docs"
    out.mkdir()
    dest.mkdir()
    (out / "report.md").write_text("# title\n\n![fig2](fig2.png)\n\ntext ![a](figS_a.png) and "
                                   "[a link](../other.md)\n")
    (out / "fig2.png").write_bytes(b"png2")
    (out / "figS_a.png").write_bytes(b"pngS")
    (out / "unlinked.png").write_bytes(b"x")
    written = publish_report(out, dest, "medium_", note="Committed copy.")
    assert written == ["medium_report.md", "medium_fig2.png", "medium_figS_a.png"]
    text = (dest / "medium_report.md").read_text()
    assert text.startswith("# title\n\n> Committed copy.\n")
    assert "](medium_fig2.png)" in text and "](medium_figS_a.png)" in text
    assert "](fig2.png)" not in text and "](../other.md)" in text
    assert (dest / "medium_fig2.png").read_bytes() == b"png2"
    assert not (dest / "medium_unlinked.png").exists()
    # a link the copy cannot follow is refused, not left dangling
    (out / "report.md").write_text("# t\n\n![x](./sub/fig.png)\n")
    with pytest.raises(ValueError, match="sub/fig.png"):
        publish_report(out, dest, "medium_")
