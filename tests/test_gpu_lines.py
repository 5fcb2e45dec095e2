"""GPU feature lines (glvol/features/gpu_lines.py) against the host reference (glvol/features/lines.py).

Tolerance: the GPU evaluates the line terms in float32, the host in float64. Segments are matched as
sets keyed by face; every face the host finds must be found by the GPU and vice versa, except faces
whose decision is within float32 rounding (a corner value of the zero-set function below
``AMBIGUOUS`` times its largest magnitude on the mesh, an endpoint's n . v below that, or a strength
within ``AMBIGUOUS`` of its threshold); matched segments have their endpoints within 1e-4 of the
face's size (its longest edge).
"""
from __future__ import annotations

import numpy as np
import pytest
import trimesh

from glvol.errors import GlvolError
from glvol.features import FeatureLines
from glvol.features.gpu_lines import GPU_KINDS, GpuFeatureLines
from glvol.features.lines import SUGGESTIVE_CONTOUR_THRESHOLD, SUGGESTIVE_HIGHLIGHT_THRESHOLD, view_terms
from glvol.scene.camera import Camera

AMBIGUOUS = 1e-4
ENDPOINT_TOLERANCE = 1e-4   # of the face size


def bumpy_sphere() -> trimesh.Trimesh:
    """An icosphere with smooth bumps: concave regions, so suggestive contours and highlights exist."""
    s = trimesh.creation.icosphere(4)
    v = s.vertices
    r = 1.0 + 0.12 * np.sin(3 * v[:, 0]) * np.sin(4 * v[:, 1]) * np.cos(3 * v[:, 2])
    return trimesh.Trimesh(v * r[:, None], s.faces, process=False)


@pytest.fixture(scope="module")
def torus():
    return FeatureLines(trimesh.creation.torus(1.0, 0.35, 96, 48))


@pytest.fixture(scope="module")
def bumpy():
    return FeatureLines(bumpy_sphere())


def ambiguous_faces(lines: FeatureLines, view, kind: str) -> set:
    """Faces whose line decision for ``kind`` lies within float32 rounding (see the module docstring)."""
    c = lines.curvature
    ndotv, kr, dwkr = view_terms(c, view)
    near = lambda x: np.abs(x) < AMBIGUOUS * max(np.abs(x).max(), 1e-30)
    close = near(ndotv)[c.faces].any(axis=1)
    if kind != "contours":
        close |= near(kr)[c.faces].any(axis=1)
        # Faces crossed by k_r = 0 whose strength or front test is near its bound.
        threshold = SUGGESTIVE_CONTOUR_THRESHOLD if kind == "suggestive_contours" else SUGGESTIVE_HIGHLIGHT_THRESHOLD
        for k, sign in (("suggestive_contours", 1.0), ("suggestive_highlights", -1.0)):
            if k != kind:
                continue
            everything = lines._radial_zero_set(view, sign, -np.inf, kind)    # no strength threshold
            s = everything.strength
            close[everything.faces[np.abs(s - threshold) < AMBIGUOUS * max(1.0, threshold)]] = True
        d = np.abs(dwkr) * c.feature_size ** 2
        close |= (d < AMBIGUOUS)[c.faces].any(axis=1) & near(kr)[c.faces].any(axis=1)
    return set(np.flatnonzero(close).tolist())


def assert_same_segments(lines: FeatureLines, gpu_set, host_set, view, kind):
    host = {int(f): s for f, s in zip(host_set.faces, host_set.segments)}
    device = {int(f): s for f, s in zip(gpu_set.faces, gpu_set.segments)}
    assert len(device) == len(gpu_set), f"{kind}: the GPU emitted a face twice"
    differing = set(host) ^ set(device)
    assert differing <= ambiguous_faces(lines, view, kind), f"{kind}: faces {sorted(differing)[:10]} differ"
    assert len(differing) <= max(2, 0.01 * len(host)), f"{kind}: {len(differing)} of {len(host)} faces differ"
    c = lines.curvature
    for f in set(host) & set(device):
        P = c.vertices[c.faces[f]]
        size = np.linalg.norm(P - np.roll(P, 1, axis=0), axis=1).max()
        assert np.abs(device[f] - host[f]).max() <= ENDPOINT_TOLERANCE * size, f"{kind}: face {f}"


def gpu_line_sets(glctx, lines, view, **options):
    gpu = GpuFeatureLines(glctx, lines, **options)
    try:
        gpu.run(view)
        return gpu.line_sets(), gpu.counts()
    finally:
        gpu.release()


VIEWS = [np.array([3.0, 1.0, 2.0]), np.array([-0.5, 2.5, 0.8])]


@pytest.mark.parametrize("kind", GPU_KINDS)
@pytest.mark.parametrize("view", range(len(VIEWS)))
def test_gpu_lines_equal_the_host_lines_on_a_torus(glctx, torus, kind, view):
    eye = VIEWS[view]
    sets, _ = gpu_line_sets(glctx, torus, eye)
    host = getattr(torus, kind)(eye)
    assert len(host) > 0
    assert_same_segments(torus, sets[kind], host, eye, kind)


@pytest.mark.parametrize("kind", GPU_KINDS)
def test_gpu_lines_equal_the_host_lines_on_a_bumpy_sphere(glctx, bumpy, kind):
    eye = VIEWS[0]
    sets, _ = gpu_line_sets(glctx, bumpy, eye)
    host = getattr(bumpy, kind)(eye)
    assert len(host) > 0
    assert_same_segments(bumpy, sets[kind], host, eye, kind)


@pytest.mark.parametrize("kind", GPU_KINDS)
def test_gpu_lines_equal_the_host_lines_for_an_orthographic_camera(glctx, bumpy, kind):
    camera = Camera(eye=(2.0, -2.0, 1.0), target=(0.0, 0.0, 0.0), projection="orthographic", ortho_height=3.0)
    sets, _ = gpu_line_sets(glctx, bumpy, camera)
    host = getattr(bumpy, kind)(camera)
    assert len(host) > 0
    assert_same_segments(bumpy, sets[kind], host, camera, kind)


def test_gpu_strengths_equal_the_host_strengths(glctx, bumpy):
    eye = VIEWS[0]
    sets, _ = gpu_line_sets(glctx, bumpy, eye)
    host = bumpy.suggestive_contours(eye)
    by_face = dict(zip(sets["suggestive_contours"].faces.tolist(), sets["suggestive_contours"].strength))
    common = [(by_face[f], s) for f, s in zip(host.faces.tolist(), host.strength) if f in by_face]
    gpu_s, host_s = np.array(common).T
    np.testing.assert_allclose(gpu_s, host_s, rtol=1e-3, atol=1e-5)


def test_segments_past_the_capacity_are_counted_as_overflow(glctx, torus):
    eye = VIEWS[0]
    host = torus.contours(eye)
    sets, counts = gpu_line_sets(glctx, torus, eye, capacity=100, grow=False)
    assert counts.requested["contours"] == len(host)
    assert counts.kept["contours"] == 100 and len(sets["contours"]) == 100
    assert counts.overflow["contours"] == len(host) - 100
    assert set(sets["contours"].faces.tolist()) <= set(host.faces.tolist())


def test_an_overflow_grows_the_capacity_for_the_next_frame(glctx, torus):
    eye = VIEWS[0]
    gpu = GpuFeatureLines(glctx, torus, capacity=100, grow=True)
    try:
        gpu.run(eye)
        assert gpu.counts().overflow["contours"] > 0
        gpu.run(eye)
        counts = gpu.counts()
        assert counts.overflow == {k: 0 for k in GPU_KINDS}
        assert len(gpu.line_sets()["contours"]) == len(torus.contours(eye))
    finally:
        gpu.release()


def test_a_flat_mesh_with_zero_area_faces_gives_the_host_lines(glctx):
    # A flat grid (k_r = 0 everywhere: no suggestive lines) folded into a ridge so that contours exist,
    # plus zero-area faces (repeated and collinear vertices) that the curvature drops.
    x, y = np.meshgrid(np.linspace(-1, 1, 9), np.linspace(-1, 1, 9))
    z = np.abs(x) * 0.5
    v = np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1)
    f = []
    for i in range(8):
        for j in range(8):
            a, b, c, d = i * 9 + j, i * 9 + j + 1, (i + 1) * 9 + j, (i + 1) * 9 + j + 1
            f += [(a, b, d), (a, d, c)]
    f += [(0, 0, 1), (0, 1, 2)]      # repeated vertex; three collinear vertices of the first row
    lines = FeatureLines(v, np.array(f))
    assert lines.curvature.skipped_faces == 2
    eye = np.array([0.3, -0.2, 3.0])
    sets, counts = gpu_line_sets(glctx, lines, eye)
    for kind in GPU_KINDS:
        assert_same_segments(lines, sets[kind], getattr(lines, kind)(eye), eye, kind)
    assert counts.overflow == {k: 0 for k in GPU_KINDS}


def test_an_unknown_kind_is_refused(glctx, torus):
    gpu = GpuFeatureLines(glctx, torus)
    try:
        with pytest.raises(GlvolError, match="unknown kind"):
            gpu.run(VIEWS[0], kinds=("ridges",))
    finally:
        gpu.release()


def test_counts_before_a_run_are_refused(glctx, torus):
    gpu = GpuFeatureLines(glctx, torus)
    try:
        with pytest.raises(GlvolError, match="run"):
            gpu.counts()
    finally:
        gpu.release()


def test_a_bad_capacity_is_refused(glctx, torus):
    with pytest.raises(GlvolError, match="capacity"):
        GpuFeatureLines(glctx, torus, capacity=0)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["bunny", "armadillo"])
@pytest.mark.parametrize("kind", GPU_KINDS)
def test_gpu_lines_equal_the_host_lines_on_the_cgal_meshes(glctx, name, kind):
    from glvol import datasets
    from glvol.bench import scenes
    try:
        mesh = scenes.simplified(datasets.mesh(name), 20000, f"{name}-20000")
    except datasets.DatasetMissing:
        pytest.skip(f"{name} is not installed")
    lines = FeatureLines(mesh.vertices, mesh.faces.astype(np.int64))
    centre = mesh.vertices.mean(axis=0)
    eye = centre + 3.0 * np.ptp(mesh.vertices, axis=0).max() * np.array([0.6, -0.7, 0.4])
    sets, _ = gpu_line_sets(glctx, lines, eye)
    host = getattr(lines, kind)(eye)
    assert len(host) > 0
    assert_same_segments(lines, sets[kind], host, eye, kind)


# ---- the feature buffer with GPU lines ---------------------------------------------------------


def feature_buffer_frames(glctx, gpu_lines: bool):
    from glvol.adaptive.features import FeatureBuffer
    from glvol.features import FeatureMesh
    mesh = bumpy_sphere()
    camera = Camera(eye=(0.0, -4.0, 1.5), target=(0.0, 0.0, 0.0), up=(0, 0, 1), fov_y=40.0, width=96, height=96)
    buffer = FeatureBuffer(glctx, [FeatureMesh(mesh.vertices, mesh.faces.astype(np.int64))], gpu_lines=gpu_lines)
    try:
        return buffer.render(camera)
    finally:
        buffer.release()


def test_the_feature_buffer_with_gpu_lines_equals_the_one_with_host_lines(glctx):
    gpu, host = feature_buffer_frames(glctx, True), feature_buffer_frames(glctx, False)
    assert gpu.segments == host.segments and gpu.segments["suggestive_contours"] > 0
    assert gpu.overflow == {k: 0 for k in GPU_KINDS}
    # Rasterizing float32 GPU endpoints against float32 host uploads: the same pixels but for a few.
    differ = np.any(gpu.color != host.color, axis=-1)
    assert differ.mean() < 0.002


@pytest.mark.slow
def test_the_line_cost_bench_section_gives_the_same_lines_on_host_and_gpu(glctx):
    from glvol.bench.adaptive import run_line_cost
    rows = run_line_cost(glctx, quick=True, full=False, frames=2)
    if not rows:
        pytest.skip("the CGAL bunny is not installed")
    assert [r["lines"] for r in rows] == ["host", "gpu"]
    host, gpu = rows
    assert host["segments"] == gpu["segments"] > 0 and gpu["overflow"] == 0
    assert gpu["fixed_ms"] > 0 and gpu["full_ms"] == host["full_ms"]


def test_a_frame_reports_the_gpu_line_overflow(glctx):
    from glvol.adaptive.features import FeatureBuffer
    from glvol.features import FeatureMesh
    mesh = bumpy_sphere()
    camera = Camera(eye=(0.0, -4.0, 1.5), target=(0.0, 0.0, 0.0), up=(0, 0, 1), fov_y=40.0, width=48, height=48)
    buffer = FeatureBuffer(glctx, [FeatureMesh(mesh.vertices, mesh.faces.astype(np.int64))])
    try:
        buffer.render(camera)                                    # creates the extractor
        extractor = buffer._gpu[0]                               # shrink its buffer to 10 segments a kind
        extractor.capacity, extractor.grow = 10, True
        extractor._allocate()
        small = buffer.render(camera)
        assert small.overflow["contours"] > 0 and small.segments["contours"] == 10   # 10 drawn, the rest counted
        grown = buffer.render(camera)
        assert grown.overflow == {k: 0 for k in GPU_KINDS} and grown.segments["contours"] > 10
    finally:
        buffer.release()


def test_the_host_lines_flag_turns_the_gpu_lines_off():
    from cli.main import _sampler_options, build_parser
    parse = lambda *extra: build_parser().parse_args(["orbit", "--demo", "--target-ms", "50", *extra])
    assert _sampler_options(parse("--host-lines"))["gpu_lines"] is False
    assert "gpu_lines" not in _sampler_options(parse())     # the default: GPU lines


def test_a_driver_without_vertex_storage_blocks_gets_the_host_lines_with_a_warning(glctx, monkeypatch):
    import warnings

    from glvol.adaptive.features import FeatureBuffer
    from glvol.errors import GlvolWarning

    class NoVertexStorage:
        def __init__(self, ctx):
            self._ctx = ctx

        def __getattr__(self, name):
            return getattr(self._ctx, name)

        @property
        def info(self):
            return {**self._ctx.info, "GL_MAX_VERTEX_SHADER_STORAGE_BLOCKS": 0}

    monkeypatch.setattr(glctx, "ctx", NoVertexStorage(glctx.ctx))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        buffer = FeatureBuffer(glctx, [], gpu_lines=True)
    assert not buffer.gpu_lines
    assert any(issubclass(w.category, GlvolWarning) and "vertex-shader storage" in str(w.message) for w in caught)
