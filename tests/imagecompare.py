"""Image comparison with stated tolerances; on failure the images and an amplified diff are written.

Style point 10: max-abs, RMS and bad-pixel-fraction limits per test, alpha compared too,
failures leave actual / expected / diff under ``test-output/``.
"""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

OUTPUT = Path(__file__).resolve().parents[1] / "test-output"
GOLDEN = Path(__file__).resolve().parents[1] / "golden"


@dataclass(frozen=True)
class Tolerance:
    max_abs: float  # largest per-channel difference
    rms: float  # root mean square over all channels and pixels
    bad_fraction: float = 0.0  # fraction of pixels allowed above bad_threshold
    bad_threshold: float = 0.02


#: The GPU renderers against the float64 reference (glvol.reference): per-channel max 0.01 on all
#: but 0.5 % of the pixels, RMS 0.003. What remains is 16-bit voxel quantization, the 4096-entry
#: TF table (nearest entry), float32 arithmetic and the texture unit's interpolation weights;
#: the 0.5 % are silhouette pixels whose centre lies on an edge, which the GPU's fill rule and
#: the reference's closed test may assign to different triangles.
REFERENCE_TOLERANCE = Tolerance(max_abs=0.01, rms=0.003, bad_fraction=0.005, bad_threshold=0.01)
#: The same without the 0.5 % of edge pixels: for :func:`reference_limits`, which states which
#: pixels are ill-conditioned instead of allowing a fraction of any pixels to be wrong.
REFERENCE_LIMITS_TOLERANCE = Tolerance(max_abs=0.01, rms=0.003, bad_fraction=0.0, bad_threshold=0.01)


@dataclass
class Comparison:
    max_abs: float
    rms: float
    bad_fraction: float


def compare(actual, expected, tol: Tolerance, name: str) -> Comparison:
    """Compare two (H, W, 4) images; raise AssertionError with the numbers when outside ``tol``.

    ``max_abs`` applies to the pixels that are not counted as bad.
    """
    a = np.asarray(actual, np.float64)
    e = np.asarray(expected, np.float64)
    assert a.shape == e.shape, f"{name}: shape {a.shape} != expected {e.shape}"
    assert np.all(np.isfinite(a)), f"{name}: the image has NaN/Inf"
    diff = np.abs(a - e)
    per_pixel = diff.max(axis=-1)
    bad = per_pixel > tol.bad_threshold
    good_max = float(per_pixel[~bad].max()) if (~bad).any() else 0.0
    c = Comparison(float(per_pixel.max()), float(np.sqrt((diff**2).mean())), float(bad.mean()))
    ok = c.rms <= tol.rms and c.bad_fraction <= tol.bad_fraction and good_max <= tol.max_abs
    if not ok:
        _write_failure(name, a, e, diff)
        raise AssertionError(
            f"{name}: max_abs {c.max_abs:.4g} (non-bad {good_max:.4g}, limit {tol.max_abs}), rms {c.rms:.4g} "
            f"(limit {tol.rms}), bad pixels {c.bad_fraction:.3%} > {tol.bad_threshold} (limit {tol.bad_fraction:.3%}); "
            f"images in {OUTPUT}/{name}-*.png"
        )
    return c


def _write_failure(name, a, e, diff):
    from glvol.imageio import write_image

    OUTPUT.mkdir(exist_ok=True)
    write_image(OUTPUT / f"{name}-actual.png", a.astype(np.float32))
    write_image(OUTPUT / f"{name}-expected.png", e.astype(np.float32))
    amplified = np.clip(diff.max(axis=-1) * 10.0, 0, 1)
    write_image(OUTPUT / f"{name}-diff.png", np.dstack([amplified] * 3 + [np.ones_like(amplified)]).astype(np.float32))
    write_exr_pair(name, a, e)


def write_exr_pair(name, a, e):
    from glvol.imageio import write_image

    write_image(OUTPUT / f"{name}-actual.exr", a.astype(np.float32))
    write_image(OUTPUT / f"{name}-expected.exr", e.astype(np.float32))


def check_golden(image, name: str, tol: Tolerance, update: bool, checked_against: str, driver: str) -> None:
    """Compare with ``golden/<name>.exr`` (tolerance recorded in ``golden/<name>.json``).

    ``update`` writes the golden instead; callers pass it only after the image matched an
    independent computation in the same test (``checked_against`` says which).
    """
    from glvol.imageio import read_exr, write_image

    GOLDEN.mkdir(exist_ok=True)
    path, meta = GOLDEN / f"{name}.exr", GOLDEN / f"{name}.json"
    if update:
        write_image(path, np.asarray(image, np.float32))
        meta.write_text(json.dumps({"tolerance": asdict(tol), "checked_against": checked_against, "driver": driver}, indent=2) + "\n")
        return
    if not path.exists():
        OUTPUT.mkdir(exist_ok=True)
        write_image(OUTPUT / f"{name}-candidate.exr", np.asarray(image, np.float32))
        raise AssertionError(f"missing golden {path}; a candidate was written to {OUTPUT}; "
                             "create goldens with pytest --update-golden after checking the render")
    recorded = Tolerance(**json.loads(meta.read_text())["tolerance"])
    compare(image, read_exr(path), recorded, f"golden-{name}")


# ---- ill-conditioned pixels ---------------------------------------------------------------------

#: How far a ray is moved, in pixels, to decide whether its pixel is ill-conditioned: 4 steps of
#: the rasterizer's sub-pixel grid (GL_SUBPIXEL_BITS = 8 on Mesa llvmpipe: vertices snap to
#: 1/256 pixel, which moves an edge by at most ~1/362 pixel), i.e. 1/64 pixel.
NUDGE_SUBPIXELS = 4


#: How far a ray's origin is moved along x, y and z, in float32 ulps of the scene's largest
#: coordinate: the GPU holds the eye and the vertices in float32 and transforms and interpolates
#: them (a few ulps each), so an eye on a face's plane in float64 lies a few ulps off it there
#: (2 ulps measured on a random scene), and a ray that grazes the face meets it at
#: t = offset / angle, beyond the group tolerance for angles below offset / 1e-4 mm.
ORIGIN_ULPS = 16


def origin_shift(scene, camera) -> float:
    """The origin shift of :func:`reference_limits`, mm: :data:`ORIGIN_ULPS` float32 ulps of the
    largest coordinate of the scene's bounds and the eye."""
    largest = max(float(np.abs(scene.bounds()).max()), float(np.abs(camera.eye).max()), 1.0)
    return ORIGIN_ULPS * float(np.spacing(np.float32(largest)))


def nudge_pixels(glctx) -> float:
    """The nudge of :func:`reference_limits` for ``glctx``'s rasterizer, in pixels."""
    bits = int(glctx.info.get("GL_SUBPIXEL_BITS") or 4)  # GL 4.3 requires at least 4
    return NUDGE_SUBPIXELS / 2.0**bits


def nudged_camera(camera, dx: float, dy: float):
    """``camera`` with every ray moved by (dx, dy) pixels in the image plane (x right, y up).

    Orthographic: eye and target move together, so the rays shift sideways. Perspective: the
    target moves, so the rays turn about the eye (which stays where it is, on a face or not).
    """
    from glvol.scene import Camera

    view = camera.view_from_world()
    right, up = view[0, :3], view[1, :3]
    distance = float(np.linalg.norm(camera.target - camera.eye))
    if camera.projection == "orthographic":
        pixel_mm = camera.ortho_height / camera.height
        shift = pixel_mm * (dx * right + dy * up)
        eye, target = camera.eye + shift, camera.target + shift
    else:
        pixel_mm = 2.0 * distance * np.tan(np.radians(camera.fov_y) / 2) / camera.height
        eye, target = camera.eye, camera.target + pixel_mm * (dx * right + dy * up)
    return Camera(eye, target, camera.up, camera.fov_y, camera.projection, camera.ortho_height, camera.width,
                  camera.height)


@dataclass
class ReferenceLimits:
    """What :func:`reference_limits` found: the expected image and the pixels it treated apart."""

    expected: np.ndarray  # (H, W, 4) the reference, each ill-conditioned pixel's closest limit, edge-on pixels as drawn
    ill_conditioned: np.ndarray  # (H, W) bool: the reference changes when the ray moves by the nudge
    edge_on: np.ndarray  # (H, W) bool: the ray runs in the plane of a triangle it crosses (not compared)
    checked: int  # pixels whose rays were moved (those off by more than the threshold)


def reference_limits(scene, camera, image, reference, nudge: float, threshold: float = REFERENCE_LIMITS_TOLERANCE.bad_threshold,
                     **reference_options) -> ReferenceLimits:
    """The reference an image must match, where some of its pixels are ill-conditioned.

    The rule (docs/rendering-model.md, "Comparing renderers"), for the pixels that differ from
    ``reference`` by more than ``threshold`` (a pixel within it needs no rule):

    * *ill-conditioned*: moving the pixel's ray by ``nudge`` pixels (left, right, down or up),
      or its origin by :func:`origin_shift` along x, y or z, changes the reference by more than
      ``threshold`` in some channel: its ray grazes an edge or a silhouette within the
      rasterizer's sub-pixel precision, or grazes a face that holds the eye within float32's
      resolution (whether that face is at the ray origin, within the group tolerance, is then a
      matter of rounding). Such a pixel must match one of its *limits*, the reference at its ray
      or at one of the ten moved ones (the expected value is the limit closest to ``image``);
    * *edge-on* (:func:`edge_on_rays`): the ray runs in the plane of a boundary triangle it
      crosses, within the nudge. The triangle's image at that pixel is thinner than the nudge
      (a line, for a ray in its plane), so the rasterizer produces its fragments or not by
      rounding, at depths interpolated across a triangle of no area: the pixel has no defined
      value, and is not compared (its expected value is ``image``'s);
    * every other pixel must match the reference at its ray.
    """
    from glvol.reference import trace_rays

    image = np.asarray(image, np.float64)
    expected = np.array(reference, np.float64)
    off = np.abs(image - expected).max(axis=-1) > threshold
    rows, cols = np.nonzero(off)
    ill = np.zeros(off.shape, bool)
    edge_on = np.zeros(off.shape, bool)
    if len(rows):
        lights = [light.resolved(camera) for light in scene.lights]
        origins, directions = camera.rays()
        limits = [expected[rows, cols]]
        for dx, dy in ((-nudge, 0.0), (nudge, 0.0), (0.0, -nudge), (0.0, nudge)):
            moved_origins, moved_directions = nudged_camera(camera, dx, dy).rays()
            limits.append(trace_rays(scene, moved_origins[rows, cols], moved_directions[rows, cols], lights,
                                     **reference_options))
        shift = origin_shift(scene, camera)
        for axis in range(3):
            for sign in (-1.0, 1.0):
                moved_origins = origins[rows, cols].copy()
                moved_origins[:, axis] += sign * shift
                limits.append(trace_rays(scene, moved_origins, directions[rows, cols], lights, **reference_options))
        limits = np.stack(limits)  # (11, n, 4): the ray's own reference first
        moved_by = np.abs(limits[1:] - limits[0]).max(axis=-1).max(axis=0)
        ill[rows, cols] = moved_by > threshold
        closest = np.argmin(np.abs(limits - image[rows, cols]).max(axis=-1), axis=0)
        pick = np.where(ill[rows, cols], closest, 0)
        expected[rows, cols] = limits[pick, np.arange(len(rows))]
        edge_on[rows, cols] = edge_on_rays(scene, camera, origins[rows, cols], directions[rows, cols], nudge)
        expected[edge_on] = image[edge_on]
    return ReferenceLimits(expected, ill, edge_on, int(len(rows)))


def edge_on_rays(scene, camera, origins, directions, nudge: float) -> np.ndarray:
    """(n,) bool: rays that run in the plane of a boundary triangle they cross, within the nudge.

    Seen from the camera, a triangle (unit normal n) is thin across the image direction ``n'``
    (n without its component along the ray d); seen edge-on, a line. A ray is *edge-on* to a
    triangle ahead of it (some vertex at ``t > 0``) when the triangle's image there is thinner
    than ``nudge`` pixels and the ray passes through it within ``nudge`` pixels. Image offsets
    across the ray: ``n' . (v - o)`` in mm for an orthographic camera (a pixel is
    ``ortho_height / height`` mm), ``n' . (v - o) / t_v`` in radians for a perspective one (a
    pixel is about ``2 tan(fov / 2) / height``: the image of a triangle whose plane holds the
    eye is a line, whatever the triangle). Along the thin image the ray must lie within the
    triangle's extent (in mm, at least the 1e-4 mm group tolerance).
    """
    from glvol.reference import GROUP_EPSILON_ABS
    from glvol.scene.transform import transform_points

    origins, directions = np.atleast_2d(origins), np.atleast_2d(directions)
    orthographic = camera.projection == "orthographic"
    pixel = camera.ortho_height / camera.height if orthographic else 2.0 * np.tan(np.radians(camera.fov_y) / 2) / camera.height
    tol_across = nudge * pixel  # mm (orthographic) or radians (perspective)
    out = np.zeros(len(origins), bool)
    for leaf in scene.leaves():
        tri = transform_points(leaf.world_from_object, leaf.boundary.vertices)[leaf.boundary.faces.astype(np.int64)]
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        for i, (o, d) in enumerate(zip(origins, directions)):
            rel = tri - o  # (T, 3 vertices, 3) from the ray origin
            t = rel @ d  # (T, 3) each vertex's foot on the ray
            n_across = n - np.outer(n @ d, d)  # n', (T, 3)
            length = np.linalg.norm(n_across, axis=1)
            seen = length > 1e-9  # a triangle facing the ray is no line
            n_across[seen] /= length[seen, None]
            across = np.einsum("tvk,tk->tv", rel, n_across)  # (T, 3) mm across the thin image
            along = np.einsum("tvk,tk->tv", rel, np.cross(n_across, d))  # (T, 3) mm along it
            if orthographic:
                image, ok = across, np.ones(t.shape, bool)
            else:  # angles; a vertex at the eye has no direction and is left out
                ok = np.abs(t) > 1e-9
                image = np.divide(across, t, out=np.zeros_like(across), where=ok)
            lo = np.where(ok, image, np.inf).min(axis=1)
            hi = np.where(ok, image, -np.inf).max(axis=1)
            tol_along = np.maximum(nudge * pixel * (1.0 if orthographic else np.abs(t).max(axis=1)), GROUP_EPSILON_ABS)
            edge_on = (seen & (t.max(axis=1) > 0) & (hi - lo <= tol_across) & (lo <= tol_across) & (hi >= -tol_across)
                       & (along.min(axis=1) <= tol_along) & (along.max(axis=1) >= -tol_along))
            out[i] |= bool(np.any(edge_on))
    return out
