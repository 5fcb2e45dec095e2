"""glvol gallery (thesis Ch. 8): the TF union, the build on tiny registered volumes, scene files that
render to the thumbnails, AND thumbnails (the ray kernel's AND groups) against the float64 reference,
and the server's API.

The browser tests of the page are in tests/test_gallery_browser.py (they use :func:`tiny_gallery`).
"""
import base64
import json
import re
import urllib.error
import urllib.request

import numpy as np
import pytest

from glvol import Volume, read_png
from glvol.errors import GlvolError, ValidationError
from glvol.gallery import GalleryServer, View, adjusted, build_gallery, union_tf
from glvol.io import save_volume
from glvol.scene.transfer import TransferFunction
from tf_cases import tissue_phantom

SIZE = 32  # thumbnail edge: the renders take milliseconds


def tiny_volumes(folder):
    """Two registered 64^3 volumes on one grid, as NIfTI files: the tissue phantom (three classes) and a
    blurred, noisy map of its class 1 (about 0 and 200), like a T1 and a grey-matter probability map."""
    data, labels = tissue_phantom(noise=4.0, seed=0)
    from scipy.ndimage import gaussian_filter

    noise = np.random.default_rng(1).normal(0.0, 4.0, labels.shape)
    gm = (gaussian_filter(np.where(labels == 1, 200.0, 0.0), 0.7) + noise).astype(np.float32)
    paths = []
    for name, d in (("t1", data), ("gm", gm)):
        path = folder / f"{name}.nii.gz"
        save_volume(Volume(d, spacing=(1.0, 1.0, 1.0), name=name), path)
        paths.append(str(path))
    return paths


def tiny_gallery(folder):
    """The gallery of :func:`tiny_volumes` at ``SIZE`` px, in ``folder / 'gallery'``."""
    return build_gallery(tiny_volumes(folder), folder / "gallery", size=SIZE, progress=False)


@pytest.fixture(scope="module")
def gallery(tmp_path_factory, glctx):
    return tiny_gallery(tmp_path_factory.mktemp("gallery"))


def tf(points, name="t"):
    return TransferFunction(np.asarray(points, float), name=name)


# ---- the union of TFs, adjustments, requests ----------------------------------------------------

def test_union_of_disjoint_tfs_keeps_each_one_on_its_range():
    a = tf([[0, 1, 0, 0, 0], [10, 1, 0, 0, 0.5], [20, 1, 0, 0, 0]])
    b = tf([[30, 0, 0, 1, 0], [40, 0, 0, 1, 0.8], [50, 0, 0, 1, 0]])
    u = union_tf([a, b], "u")
    for t, xs in ((a, np.linspace(0, 20, 81)), (b, np.linspace(30, 50, 81))):
        assert np.allclose(u.rgba(xs), t.rgba(xs))
    assert np.all(u.rgba(np.linspace(20, 30, 41))[:, 3] == 0)


def test_union_of_overlapping_tfs_is_their_upper_envelope():
    a = tf([[0, 1, 0, 0, 0], [10, 1, 0, 0, 1.0], [20, 1, 0, 0, 0]])
    b = tf([[5, 0, 0, 1, 0.6], [25, 0, 0, 1, 0.6]])
    u = union_tf([a, b], "u")
    xs = np.linspace(0, 25, 501)
    assert np.allclose(u.rgba(xs)[:, 3], np.maximum(a.rgba(xs)[:, 3], b.rgba(xs)[:, 3]), atol=1e-9)


def test_adjusted_scales_opacity_clipped_to_one_and_recolours():
    t = adjusted(tf([[0, 1, 0, 0, 0], [10, 1, 0, 0, 0.4], [20, 1, 0, 0, 0.8]]), 2.0, (0.0, 1.0, 0.0))
    assert np.allclose(t.points[:, 4], [0.0, 0.8, 1.0])
    assert np.allclose(t.points[:, 1:4], [0.0, 1.0, 0.0])


@pytest.mark.parametrize("body, message", [
    ({"entries": []}, "non-empty list"),
    ({"entries": "a"}, "non-empty list"),
    ({"entries": ["a"], "size": 5}, "size"),
    ({"entries": ["a"], "opacity": 0}, "opacity"),
    ({"entries": ["a"], "color": "red"}, "#rrggbb"),
    ({"entries": ["a"], "elevation": 95}, "elevation"),
    ({"entries": ["a"], "zoom": 2}, "unknown key"),
    ({}, "missing key 'entries'"),
    ([1, 2], "JSON object"),
])
def test_a_bad_render_request_is_refused_with_what_is_wrong(body, message):
    with pytest.raises(ValidationError, match=message):
        View.from_request(body)


# ---- the build ------------------------------------------------------------------------------------

def test_build_writes_page_thumbnails_tfs_scenes_and_contact_sheet(gallery):
    d = gallery.directory
    for name in ("index.html", "gallery.css", "gallery.js", "gallery-data.js", "gallery.json", "mode.js",
                 "contact_sheet.png"):
        assert (d / name).is_file(), name
    for e in gallery.entries:
        assert read_png(d / "thumbs" / f"{e.id}.png").shape == (SIZE, SIZE, 3)
        tables = json.loads((d / "tf" / f"{e.id}.json").read_text())["transfer_functions"]
        assert all("points" in t for t in tables.values())
        assert (d / "scenes" / f"{e.id}.toml").is_file()


def test_build_finds_the_phantom_classes_and_useful_and_or_pairs(gallery):
    kinds = [e.kind for e in gallery.entries]
    assert kinds.count("initial") >= 4  # three phantom classes + the map's structure
    assert "and" in kinds and "or" in kinds


def test_build_drops_inhomogeneous_combinations_with_the_reason(gallery):
    assert gallery.dropped, "AND of the map with another class's range classifies nothing or scattered voxels"
    assert all(re.search(r"classifies (no voxel|only|an inhomogeneous)", d["reason"]) for d in gallery.dropped)


def test_page_assets_load_nothing_from_the_network(gallery):
    for name in ("index.html", "gallery.css", "gallery.js"):
        text = (gallery.directory / name).read_text()
        assert not re.search(r"(https?:)?//[a-z0-9]", text.replace("data:,", "")), name


def test_every_thumbnails_scene_file_renders_to_the_thumbnail(gallery, tmp_path):
    from cli.main import main

    for e in gallery.entries:
        out = tmp_path / f"{e.id}.png"
        assert main(["render", str(gallery.directory / "scenes" / f"{e.id}.toml"), "-o", str(out)]) == 0
        assert np.array_equal(read_png(out), read_png(gallery.directory / "thumbs" / f"{e.id}.png")), e.id


def test_and_thumbnails_are_the_pairs_tfs_in_one_and_group_of_the_ray_kernel(gallery):
    # AND entries are drawn by the ray kernel's separable specialization (glsl/lib/separable_tf.glsl):
    # the pair's two TFs (SeparableTF.from_ranges, as rebuilt from the build's analyses) in one AND
    # group, and the thumbnail is the float64 reference renderer's image of that scene (8-bit PNG).
    from glvol.gallery.model import build_scene, view_camera
    from glvol.io import load_volume
    from glvol.reference import render_reference
    from glvol.tf import SeparableTF, analyze

    e = next(e for e in gallery.entries if e.kind == "and")
    volumes = {n: load_volume(gallery.directory.parent / f"{n}.nii.gz", name=n) for n in ("t1", "gm")}
    a, b = analyze(volumes["t1"]), analyze(volumes["gm"])
    ia, ib = (int(k) for k in re.match(r"t1_(\d+)_and_gm_(\d+)", e.id).groups())
    sep = SeparableTF.from_ranges([a.structures[ia], b.structures[ib]], [a.binning.width, b.binning.width], "and",
                                  name=e.id)
    assert [(l.volume, l.group) for l in e.layers] == [("t1", e.id), ("gm", e.id)]
    for layer, expected in zip(e.layers, sep.transfer_functions):
        assert np.array_equal(layer.tf.points, expected.points)
    scene = build_scene(e.layers, volumes)
    (group,) = scene.separable
    assert group.op == "and" and len(group.leaves) == 2
    data = json.loads((gallery.directory / "gallery.json").read_text())
    view = data["view"]
    camera = view_camera(data["bounds"], View(entries=(e.id,), size=SIZE, azimuth=view["azimuth"],
                                              elevation=view["elevation"]))
    reference = render_reference(scene, camera, step_factor=view["step_factor"])
    thumb = read_png(gallery.directory / "thumbs" / f"{e.id}.png")
    assert np.abs(thumb - np.clip(reference[..., :3], 0, 1)).max() <= 0.01 + 1 / 255
    assert reference[..., 3].max() > 0.1  # the AND shows something
    assert "[separable.and_0]" in (gallery.directory / "scenes" / f"{e.id}.toml").read_text()


def test_build_refuses_an_existing_folder_that_is_not_a_gallery(tmp_path):
    (tmp_path / "keep.txt").write_text("mine")
    with pytest.raises(GlvolError, match="not a glvol gallery"):
        build_gallery(["mni_t1"], tmp_path, size=SIZE, progress=False)
    assert (tmp_path / "keep.txt").read_text() == "mine"


def test_a_failed_rebuild_leaves_the_old_gallery_as_it_was(gallery):
    before = (gallery.directory / "gallery.json").read_text()
    with pytest.raises(GlvolError, match="neither a volume dataset"):
        build_gallery(["no_such_volume.nii.gz"], gallery.directory, size=SIZE, progress=False)
    assert (gallery.directory / "gallery.json").read_text() == before


def test_cli_gallery_builds_with_a_progress_bar_and_reports_the_times(gallery, tmp_path, capsys):
    from cli.main import main

    gm = str(gallery.directory.parent / "gm.nii.gz")
    assert main(["gallery", gm, "-o", str(tmp_path / "g"), "--size", "16"]) == 0
    err = capsys.readouterr().err
    assert "glvol gallery: rendering" in err  # tqdm
    assert re.search(r"gallery of \d+ thumbnails .* analysis [\d.]+ s, rendering [\d.]+ s", err)
    assert (tmp_path / "g" / "index.html").is_file()


def test_cli_gallery_errors_are_one_line_with_exit_code_2(tmp_path, capsys):
    from cli.main import main

    assert main(["gallery", "mni_t1"]) == 2
    assert main(["gallery", "nope_volume", "-o", str(tmp_path / "g")]) == 2
    assert main(["gallery", "serve", str(tmp_path)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 3 and all(line.startswith("glvol: error:") for line in lines)


def test_a_volume_without_structure_gives_a_gallery_saying_so(tmp_path, glctx):
    noise = np.random.default_rng(0).normal(0, 1, (24, 24, 24)).astype(np.float32)
    save_volume(Volume(noise, name="noise"), tmp_path / "noise.nii.gz")
    g = build_gallery([str(tmp_path / "noise.nii.gz")], tmp_path / "g", size=SIZE, progress=False)
    assert g.entries == [] and any("no structure found" in m for m in g.messages)
    assert "no structure found" in (tmp_path / "g" / "gallery.json").read_text()


# ---- the server ---------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def server(gallery):
    with GalleryServer(gallery.directory, port=0, quiet=True).start() as s:
        yield s


def post(server, path, body, raw=None):
    data = raw if raw is not None else json.dumps(body).encode()
    req = urllib.request.Request(server.url + path.lstrip("/"), data=data, method="POST",
                                 headers={"Content-Type": "application/json"})
    try:
        with urllib.request.urlopen(req, timeout=60) as r:
            return r.status, r.read()
    except urllib.error.HTTPError as exc:
        return exc.code, exc.read()


def get(server, path):
    try:
        with urllib.request.urlopen(server.url + path.lstrip("/"), timeout=60) as r:
            return r.status, r.read()
    except urllib.error.HTTPError as exc:
        return exc.code, exc.read()


def png_of(data_url):
    import cv2

    raw = base64.b64decode(data_url.split(",", 1)[1])
    return cv2.imdecode(np.frombuffer(raw, np.uint8), cv2.IMREAD_COLOR)[..., ::-1] / 255.0


def test_server_listens_on_loopback_by_default(server):
    assert server.url.startswith("http://127.0.0.1:")


def test_server_serves_the_page_in_server_mode(server):
    assert get(server, "/")[0] == 200
    assert get(server, "/mode.js") == (200, b"window.GLVOL_SERVER = true;\n")


def test_combined_render_scene_file_renders_to_the_same_image(server, gallery, tmp_path):
    from cli.main import main

    ids = [e.id for e in gallery.entries if e.kind == "initial"][:2]
    status, body = post(server, "/api/render", {"entries": ids, "opacity": 1.5, "color": "#56b4e9",
                                                "azimuth": 60, "size": 48})
    assert status == 200
    reply = json.loads(body)
    scene = tmp_path / "combined.toml"
    scene.write_text(reply["scene"])
    assert main(["render", str(scene), "-o", str(tmp_path / "combined.png")]) == 0
    served = png_of(reply["image"])
    assert served.shape == (48, 48, 3) and served.max() > 0
    assert np.array_equal(np.round(served * 255), np.round(read_png(tmp_path / "combined.png") * 255))


def test_combining_two_thumbnails_shows_both_structures(server, gallery):
    ids = [e.id for e in gallery.entries if e.kind == "initial"][:2]
    images = [png_of(json.loads(post(server, "/api/render", {"entries": [i], "size": 32})[1])["image"]) for i in ids]
    both = png_of(json.loads(post(server, "/api/render", {"entries": ids, "size": 32})[1])["image"])
    for image in images:
        covered = image.max(axis=2) > 0.05
        assert (both.max(axis=2)[covered] > 0.02).mean() > 0.8


@pytest.mark.parametrize("body, raw, status, message", [
    (None, b"{not json", 400, "not JSON"),
    ({"entries": ["no_such_thumbnail"]}, None, 400, "unknown thumbnail id"),
    ({"entries": ["x"], "size": 100000}, None, 400, "size"),
    (None, b"x" * 70000, 413, "at most"),
])
def test_a_bad_request_gets_a_clear_4xx_json_error(server, body, raw, status, message):
    code, reply = post(server, "/api/render", body, raw)
    assert code == status
    assert message in json.loads(reply)["error"]


def test_unknown_paths_and_methods_get_json_errors(server):
    assert get(server, "/api/render")[0] == 405
    assert get(server, "/api/nothing")[0] == 404
    assert get(server, "/../../etc/passwd")[0] == 404
    code, body = get(server, "/no_such_file.png")
    assert code == 404 and "error" in json.loads(body)


def test_the_server_keeps_answering_after_bad_requests(server):
    for raw in (b"[", b"{}", b'{"entries": [1]}'):
        post(server, "/api/render", None, raw)
    status, body = get(server, "/api/status")
    assert status == 200 and json.loads(body)["entries"] > 0


def test_scene_endpoint_answers_a_scene_file_download(server, gallery):
    from glvol.scene.io import load_scene_text

    status, body = post(server, "/api/scene", {"entries": [gallery.entries[0].id]})
    assert status == 200
    assert load_scene_text(body.decode()).camera is not None


def test_concurrent_requests_are_queued_and_all_answered(server, gallery):
    from concurrent.futures import ThreadPoolExecutor

    ids = [e.id for e in gallery.entries]
    bodies = [{"entries": [ids[k % len(ids)]], "size": 24, "azimuth": 30 * k} for k in range(6)]
    with ThreadPoolExecutor(6) as pool:
        replies = list(pool.map(lambda b: post(server, "/api/render", b), bodies))
    assert [code for code, _ in replies] == [200] * 6


def test_a_full_render_queue_refuses_more_work_instead_of_growing(glctx):
    import threading

    from glvol.gallery.render import QUEUE_LIMIT, Busy, RenderWorker

    worker = RenderWorker()
    release = threading.Event()
    try:
        worker.submit(lambda ctx: release.wait(30))  # the running job
        futures = []
        with pytest.raises(Busy, match="queue is full"):
            for _ in range(QUEUE_LIMIT + 2):
                futures.append(worker.submit(lambda ctx: None))
    finally:
        release.set()
        worker.close()
