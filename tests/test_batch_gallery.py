"""TF gallery thumbnails as batch tasks (glvol.batch.gallery_tasks) give the in-process gallery's files to the byte.

The gallery is test_gallery's tiny one (two registered 64³ volumes, 32 px thumbnails); the cluster run is
``glvol gallery ... --workers 2`` (a 2-worker LocalCluster, a few seconds to start).
"""
from __future__ import annotations

from pathlib import Path

import pytest

from glvol.batch import gallery_tasks
from glvol.errors import GlvolError
from glvol.gallery import build_gallery

from test_gallery import SIZE, tiny_volumes

#: Everything of a gallery but its data files, which carry the build's time ("created").
TIMESTAMPED = {"gallery.json", "gallery-data.js"}


def _files(folder: Path) -> dict:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file() and p.name not in TIMESTAMPED}


@pytest.fixture(scope="module")
def volumes(tmp_path_factory):
    return tiny_volumes(tmp_path_factory.mktemp("volumes"))


@pytest.fixture(scope="module")
def in_process(volumes, tmp_path_factory, glctx):
    return build_gallery(volumes, tmp_path_factory.mktemp("one") / "gallery", size=SIZE, progress=False)


def test_the_cli_with_two_workers_writes_the_in_process_gallery_byte_for_byte(volumes, in_process, tmp_path, capsys):
    pytest.importorskip("distributed", reason="pip install 'dask[distributed]' (a glvol dependency)")
    from cli.main import main

    out = tmp_path / "gallery"
    assert main(["gallery", *volumes, "-o", str(out), "--size", str(SIZE), "--workers", "2", "--no-progress"]) == 0
    assert "local Dask cluster: 2 worker processes" in capsys.readouterr().err
    want, got = _files(in_process.directory), _files(out)
    assert any(name.startswith("thumbs/") for name in want) and "contact_sheet.png" in want
    assert sorted(got) == sorted(want)
    assert [name for name in want if got[name] != want[name]] == []


def test_a_failing_thumbnail_is_named_with_its_entry_and_nothing_is_written(volumes, in_process, tmp_path,
                                                                            monkeypatch):
    from glvol.batch.cluster import ClusterSpec, open_cluster

    real = gallery_tasks._thumbnail
    second = in_process.entries[1].id

    def second_fails(vols, task):
        if task.number == 1:
            raise RuntimeError("device lost")
        return real(vols, task)

    monkeypatch.setattr(gallery_tasks, "_thumbnail", second_fails)
    out = tmp_path / "gallery"
    with open_cluster(ClusterSpec(workers=0)) as cluster:
        with pytest.raises(GlvolError, match=rf"1 of {len(in_process.entries)} thumbnails failed.*'thumbnail': 1, "
                                             rf"'entry': '{second}'.*RuntimeError: device lost; nothing written"):
            build_gallery(volumes, out, size=SIZE, progress=False, cluster=cluster)
    assert not out.exists()


def test_gallery_serve_refuses_the_cluster_flags_in_one_line(tmp_path, capsys):
    from cli.main import main

    assert main(["gallery", "serve", str(tmp_path), "--workers", "2"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("glvol: error: gallery serve: --workers") and "\n" not in err
