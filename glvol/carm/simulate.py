"""Simulated C-arm X-rays of the bead target below a patient, with their ground truth (thesis 7.1–7.3, Fig. 7.3).

An image is what an image intensifier records of the CT, the plate, its beads and the
instruments, through the X-ray physics of Eq. 5.2 and the detector's imperfections:

1. **Line integrals.** The CT's by glvol's GPU DRR (:class:`glvol.drr.gpu.DrrRenderer`, Alg. 3);
   the plate, the beads, the probe and the needle *analytically*, as chord length × μ
   (:mod:`glvol.carm.projector`, :mod:`glvol.carm.instruments`). Line integrals add, and the
   target lies where the CT holds air, so the sum is the line integral of the whole scene. Why
   not voxelize the target into the CT: a 2 mm ball must be located to a tenth of a pixel
   (≈ 0.03 mm at the plate), which a voxelized sphere reaches only at ≈ 0.1 mm voxels; the
   405 × 233 × 10 mm plate would then need 10⁹ voxels, beyond a 3D texture, and still carry a
   staircase bias. The analytic chords are exact (the tests compare them with numeric
   integration to 10⁻⁶), cost four sphere tests per ray, and are independent of the CT's grid.
2. **Pixel integration.** The detector averages *intensity* over a pixel: the target and
   instruments are evaluated at ``supersampling``² points per pixel and ``mean(exp(−L))`` is
   taken there (partial-volume at the beads' edges); the smooth CT DRR is sampled once per pixel.
3. **Image-intensifier distortion** (OpenCV's radial + tangential model,
   :class:`glvol.carm.distortion.Distortion`): every distorted pixel's sample points are moved to
   the ideal pinhole positions it shows (``undistort_points``), and rays are cast there — the
   analytic parts are exact at those positions, the CT DRR is interpolated bilinearly.
4. **Detector unsharpness**: a Gaussian blur of ``blur_px`` on the expected intensity.
5. **Field of view**: the image intensifier's circle (``field_fraction`` 1) or a collimated smaller
   one, centred on the detector; no photons arrive outside it.
6. **Quantum noise**: Poisson counts with I0 photons per unattenuated pixel
   (:func:`glvol.drr.reference.simulate_xray`), then log conversion −ln(N / I0): attenuation-
   bright images, the convention of ``glvol register``.

Geometry (world = the CT's frame, RAS mm, the CT box centred on the origin by
:meth:`glvol.drr.pose.Pose.centred`): :func:`table_placement` puts the plate below the patient,
its lines head–foot, its front face ``gap_mm`` below the posterior skin; a view
(:class:`ViewSpec`) turns the C-arm by a lateral angle (about the lines) and a craniocaudal angle
(about the plate's y axis), the tube below the table, the principal axis through an isocentre
near the prostate (:func:`glvol.carm.views.target_view` conventions).
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import validation
from ..drr.attenuation import DEFAULT_EFFECTIVE_KEV, AttenuationVolume, mu_water
from ..drr.carm import CArm
from ..drr.pose import Pose, rigid_inverse
from ..drr.reference import simulate_xray
from ..errors import ValidationError
from ..scene.transform import rotation, translation
from .chords import cylinder_chord
from .distortion import Distortion
from .instruments import Needle, Probe
from .projector import target_line_integral
from .target import BeadTarget
from .views import target_view

__all__ = ["XraySimulator", "SimulatedView", "ViewSpec", "random_specs", "table_placement", "DEFAULT_DETECTOR",
           "DEFAULT_DISTORTION", "TRUTH_FORMAT", "write_view", "read_truth"]

#: A mobile C-arm's 9" image intensifier: 512² pixels of 0.45 mm (230 mm), SDD 1000 mm, SID 750 mm.
DEFAULT_DETECTOR = CArm((512, 512), (0.45, 0.45), 1000.0, 750.0)
#: Pincushion distortion of an image intensifier: 2 % radial at the edge of the 9" field (r = 0.115
#: in normalized coordinates: k1 r² = 0.02, k2 r⁴ = 0.0035), tangential terms of ≈ 1 px there.
DEFAULT_DISTORTION = Distortion(k1=1.5, k2=20.0, p1=0.008, p2=-0.006)
#: Value of the ``format`` key of a simulated view's ground-truth JSON.
TRUTH_FORMAT = "glvol.carm.simulated_view/1"
#: Rows of the detector processed at once (bounds memory at ≈ 150 bytes per ray).
ROWS_PER_CHUNK = 64
#: A bead whose centre ray crosses more than this line integral of a probe counts as occluded (e^−3 = 5 %).
OCCLUDED_LINE_INTEGRAL = 3.0


def table_placement(ct: AttenuationVolume, ct_pose: Pose, target: BeadTarget = None, gap_mm: float = 20.0,
                    shift_mm=(0.0, 0.0)) -> np.ndarray:
    """``world_from_target`` of a plate mounted below a supine patient (world RAS, as the CT).

    The plate's lines (target x) run head–foot (world +z), across them target y is world +x,
    the plate normal (target z, from the tube towards the patient) is world +y (anterior). The
    front face lies ``gap_mm`` below the posterior skin (the lowest world y where μ exceeds half
    of water's), the plate centred under the CT's box centre, moved by ``shift_mm`` (along the
    lines, across them).

    Returns
    -------
    (4, 4) float64
    """
    validation.instance(ct, "table_placement ct", AttenuationVolume)
    validation.instance(ct_pose, "table_placement ct_pose", Pose)
    target = BeadTarget() if target is None else validation.instance(target, "table_placement target", BeadTarget)
    gap = validation.number(gap_mm, "table_placement gap_mm", lo=0.0, unit="mm")
    shift = validation.vector(shift_mm, "table_placement shift_mm", 2)
    body = np.argwhere(ct.mu > 0.5 * mu_water())
    if body.size == 0:
        raise ValidationError("table_placement: the CT holds no tissue (no μ above half of water's)")
    m = ct_pose.world_from_volume() @ ct.object_from_voxel
    y_skin = float((body @ m[1, :3] + m[1, 3]).min())
    centre_world = ct_pose.world_from_volume() @ np.append(ct.object_from_voxel[:3, :3] @ ((np.array(ct.shape) - 1) / 2.0)
                                                           + ct.object_from_voxel[:3, 3], 1.0)
    lo, hi = target.plate_bounds_mm()
    centre_target = (lo + hi) / 2.0
    w = np.eye(4)
    w[:3, :3] = np.column_stack([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # target x, y, z in world
    front = np.array([centre_world[0] + shift[1], y_skin - gap, centre_world[2] + shift[0]])
    w[:3, 3] = front - w[:3, :3] @ np.array([centre_target[0], centre_target[1], 0.0])
    return w


@dataclass(frozen=True, eq=False)
class ViewSpec:
    """One C-arm shot: the C-arm's angles and isocentre, the field, the dose, the instruments.

    Parameters
    ----------
    lateral_deg, craniocaudal_deg : float, degrees
        Tilt of the beam about the plate's lines (head–foot) and about the axis across them.
    spin_deg : float, degrees
        Turn of the detector about the beam.
    isocentre_mm : (3,) float, world mm
        The C-arm's isocentre (on the principal axis, SID from the source).
    field_fraction : float in (0, 1]
        Radius of the circular field over half the detector's smaller side (1: the whole image
        intensifier; less: collimated).
    i0 : float
        Photons per unattenuated pixel.
    probe, needle : Probe, Needle, optional
    seed : int
        Noise seed.
    """

    lateral_deg: float = 0.0
    craniocaudal_deg: float = 0.0
    spin_deg: float = 0.0
    isocentre_mm: tuple = (0.0, 0.0, 0.0)
    field_fraction: float = 1.0
    i0: float = 1.0e4
    probe: Probe = None
    needle: Needle = None
    seed: int = 0

    def __post_init__(self):
        set_ = object.__setattr__
        set_(self, "lateral_deg", validation.number(self.lateral_deg, "ViewSpec lateral_deg", lo=-60.0, hi=60.0))
        set_(self, "craniocaudal_deg", validation.number(self.craniocaudal_deg, "ViewSpec craniocaudal_deg",
                                                         lo=-60.0, hi=60.0))
        set_(self, "spin_deg", validation.number(self.spin_deg, "ViewSpec spin_deg", lo=-180.0, hi=180.0))
        set_(self, "isocentre_mm", tuple(float(v) for v in validation.vector(self.isocentre_mm,
                                                                            "ViewSpec isocentre_mm", 3)))
        set_(self, "field_fraction", validation.number(self.field_fraction, "ViewSpec field_fraction", lo=0.05,
                                                       hi=1.0))
        set_(self, "i0", validation.number(self.i0, "ViewSpec i0", lo=1.0))
        validation.instance(self.probe, "ViewSpec probe", Probe, optional=True)
        validation.instance(self.needle, "ViewSpec needle", Needle, optional=True)
        set_(self, "seed", validation.integer(self.seed, "ViewSpec seed", lo=0))

    def instruments(self) -> list:
        return [x for x in (self.probe, self.needle) if x is not None]

    def to_dict(self) -> dict:
        return {"lateral_deg": self.lateral_deg, "craniocaudal_deg": self.craniocaudal_deg,
                "spin_deg": self.spin_deg, "isocentre_mm": list(self.isocentre_mm),
                "field_fraction": self.field_fraction, "i0": self.i0,
                "instruments": [x.to_dict() for x in self.instruments()], "seed": self.seed}


def random_specs(n: int, seed: int = 0, isocentre_mm=(0.0, 0.0, 0.0), lateral_deg: float = 30.0,
                 craniocaudal_deg: float = 20.0, offset_mm=(60.0, 20.0, 20.0), collimated: float = 0.3,
                 probe: float = 0.5, needle: float = 0.5, i0_range=(3.0e3, 3.0e4)) -> list:
    """``n`` random views over the thesis's range (7.2: ±20° craniocaudal, ±30° lateral).

    Parameters
    ----------
    n, seed : int
    isocentre_mm : (3,) float, world mm
        Centre of the isocentres (the prostate); each view's is moved uniformly by ±``offset_mm``
        (world x, y, z).
    lateral_deg, craniocaudal_deg : float
        Uniform in ±these.
    collimated, probe, needle : float in [0, 1]
        Shares of views with a collimated field (field_fraction uniform in [0.4, 0.75]), with a
        probe box (20 × 20 × 60 mm of steel lying head–foot 30–60 mm above the plate), with a needle
        (18 G, 150 mm, through a point within ±25 mm of the isocentre, up to 35° off head–foot).
    i0_range : (2,) float
        I0 log-uniform in this range.

    Returns
    -------
    list of ViewSpec
    """
    n = validation.integer(n, "random_specs n", lo=1)
    rng = np.random.default_rng(validation.integer(seed, "random_specs seed", lo=0))
    base = validation.vector(isocentre_mm, "random_specs isocentre_mm", 3)
    offset = validation.vector(offset_mm, "random_specs offset_mm", 3, lo=0.0)
    lo_i0, hi_i0 = validation.vector(i0_range, "random_specs i0_range", 2, lo=1.0)
    specs = []
    for k in range(n):
        iso = base + rng.uniform(-1.0, 1.0, 3) * offset
        spec = dict(lateral_deg=rng.uniform(-1, 1) * lateral_deg, craniocaudal_deg=rng.uniform(-1, 1) * craniocaudal_deg,
                    spin_deg=rng.uniform(-5.0, 5.0), isocentre_mm=iso,
                    field_fraction=rng.uniform(0.4, 0.75) if rng.random() < collimated else 1.0,
                    i0=float(np.exp(rng.uniform(np.log(lo_i0), np.log(hi_i0)))), seed=int(seed * 100003 + k))
        if rng.random() < probe:
            centre = iso + np.array([rng.uniform(-25, 25), rng.uniform(-75, -45), rng.uniform(-30, 30)])
            spec["probe"] = Probe(translation(centre) @ rotation((0, 1, 0), rng.uniform(-25, 25)),
                                  (20.0, 20.0, 60.0))
        if rng.random() < needle:
            through = iso + rng.uniform(-25, 25, 3)
            tilt, turn = np.radians(rng.uniform(0, 35)), rng.uniform(0, 2 * np.pi)
            axis = np.array([np.sin(tilt) * np.cos(turn), np.sin(tilt) * np.sin(turn), np.cos(tilt)])
            spec["needle"] = Needle(through - 75.0 * axis, through + 75.0 * axis)
        specs.append(ViewSpec(**spec))
    return specs


@dataclass(frozen=True, eq=False)
class SimulatedView:
    """A simulated X-ray and everything that made it (the ground truth).

    Attributes
    ----------
    image : (rows, columns) float64
        Detector image, log-converted −ln(N / I0) (attenuation-bright), distorted, noisy.
    line_integral : (rows, columns) float64
        The same without noise: −ln(expected intensity / I0) (``inf`` outside the field).
    field_mask : (rows, columns) bool
        Pixels inside the field of view.
    carm : CArm
        Intrinsics and the true ``world_from_carm``.
    distortion : Distortion
    target : BeadTarget
    world_from_target : (4, 4) float64
    spec : ViewSpec
    beads : dict
        Beads whose distorted centre lies on the detector: ``index`` (m,) into
        :meth:`BeadTarget.beads_mm`, ``ideal_px`` (m, 2) pinhole detector coordinates,
        ``image_px`` (m, 2) where the distorted image shows them, ``radius_px`` (m,) projected
        radius, ``in_field``, ``occluded`` (behind a probe), ``crossed`` (under the needle),
        ``visible`` (in the field, not occluded, not crossed) — (m,) bool each.
    """

    image: np.ndarray
    line_integral: np.ndarray
    field_mask: np.ndarray
    carm: CArm
    distortion: Distortion
    target: BeadTarget
    world_from_target: np.ndarray
    spec: ViewSpec
    beads: dict = field(repr=False)

    @property
    def source_from_target(self) -> np.ndarray:
        return self.carm.source_from_world() @ self.world_from_target

    def to_dict(self) -> dict:
        """The ground truth, JSON-ready (:data:`TRUTH_FORMAT`)."""
        b = self.beads
        return {"format": TRUTH_FORMAT, "carm": self.carm.to_dict(), "distortion": self.distortion.to_dict(),
                "target": self.target.to_dict(), "world_from_target": self.world_from_target.tolist(),
                "source_from_target": self.source_from_target.tolist(), "view": self.spec.to_dict(),
                "image": {"kind": "log", "shape": list(self.image.shape)},
                "beads": {"index": b["index"].tolist(), "ideal_px": b["ideal_px"].tolist(),
                          "image_px": b["image_px"].tolist(), "radius_px": b["radius_px"].tolist(),
                          "in_field": b["in_field"].tolist(), "occluded": b["occluded"].tolist(),
                          "crossed": b["crossed"].tolist(), "visible": b["visible"].tolist()},
                "visible_beads": int(np.count_nonzero(b["visible"]))}


def write_view(view: SimulatedView, stem) -> tuple:
    """``stem``.exr (float image), ``stem``.png (16-bit preview) and ``stem``.json (ground truth), all or none.

    The EXR holds the log image in R, G and B (alpha 1), what ``glvol register`` and
    ``glvol carm pose`` read; the PNG maps [0, ``png_scale``] to [0, 65535] (``png_scale`` in the
    JSON, the 99.9th percentile of the field).

    Returns
    -------
    (exr, png, json) : Path each
    """
    from ..imageio import write_exr, write_png
    from ..io.files import atomic_outputs

    validation.instance(view, "write_view view", SimulatedView)
    stem = Path(stem)
    paths = [stem.with_name(stem.name + s) for s in (".exr", ".png", ".json")]
    img = view.image.astype(np.float32)
    scale = float(np.percentile(view.image[view.field_mask], 99.9)) if view.field_mask.any() else 1.0
    scale = scale if scale > 0 else 1.0
    truth = view.to_dict()
    truth["image"].update({"exr": paths[0].name, "png": paths[1].name, "png_scale": scale})
    with atomic_outputs(paths) as (exr, png, js):
        write_exr(exr, np.dstack([img, img, img, np.ones_like(img)]))
        write_png(png, np.clip(view.image / scale, 0.0, 1.0), bits=16)
        js.write_text(json.dumps(truth, indent=2) + "\n", encoding="utf-8")
    return tuple(paths)


def read_truth(path) -> dict:
    """A ground-truth JSON of :func:`write_view`, parsed; ``carm`` as a :class:`CArm`, ``distortion`` as a
    :class:`Distortion`, ``target`` as a :class:`BeadTarget`, matrices as arrays."""
    data = validation.parse_json(path, "simulated view JSON")
    if not isinstance(data, dict) or data.get("format") != TRUTH_FORMAT:
        raise ValidationError(f"simulated view JSON: format must be {TRUTH_FORMAT!r}")
    out = dict(data)
    out["carm"] = CArm.from_dict(data["carm"])
    out["distortion"] = Distortion.from_dict(data["distortion"])
    out["target"] = BeadTarget.from_dict(data["target"])
    for key in ("world_from_target", "source_from_target"):
        out[key] = np.asarray(data[key], dtype=np.float64)
    return out


class XraySimulator:
    """X-rays of the bead target below a CT (module docstring), one :class:`SimulatedView` per :class:`ViewSpec`.

    Parameters
    ----------
    ct : glvol.scene.Volume (HU) or AttenuationVolume, optional
        The patient; None for the target alone in air.
    carm : CArm, default :data:`DEFAULT_DETECTOR`
        Intrinsics and SID; its pose is ignored.
    distortion : Distortion, default :data:`DEFAULT_DISTORTION`
    target : BeadTarget, default ``BeadTarget()``
    world_from_target : (4, 4) float, optional
        Default :func:`table_placement` under the CT (the CT box centred on the world origin), or
        the plate centred 100 mm below the origin without a CT.
    supersampling : int, default 3
        Sample points per pixel side for the analytic parts.
    blur_px : float, default 0.5
        Gaussian σ of the detector's unsharpness, pixels (0: none).
    energy_kev : float, default 60
    glctx : GLContext, optional
        For the CT's DRR (default the shared context).
    """

    def __init__(self, ct=None, carm: CArm = None, distortion: Distortion = None, target: BeadTarget = None,
                 world_from_target=None, supersampling: int = 3, blur_px: float = 0.5,
                 energy_kev: float = DEFAULT_EFFECTIVE_KEV, glctx=None):
        self.carm = DEFAULT_DETECTOR if carm is None else validation.instance(carm, "XraySimulator carm", CArm)
        self.distortion = DEFAULT_DISTORTION if distortion is None else validation.instance(
            distortion, "XraySimulator distortion", Distortion)
        self.target = BeadTarget() if target is None else validation.instance(target, "XraySimulator target",
                                                                             BeadTarget)
        self.supersampling = validation.integer(supersampling, "XraySimulator supersampling", lo=1, hi=8)
        self.blur_px = validation.number(blur_px, "XraySimulator blur_px", lo=0.0, hi=10.0, unit="px")
        self.energy_kev = validation.number(energy_kev, "XraySimulator energy_kev", lo=1.0, hi=1000.0, unit="keV")
        self.renderer = None
        self.ct = None
        self.ct_pose = None
        if ct is not None:
            from ..drr.gpu import DrrRenderer

            self.ct = ct if isinstance(ct, AttenuationVolume) else AttenuationVolume.from_hu(ct, self.energy_kev)
            self.ct_pose = Pose.centred(self.ct)
            self.renderer = DrrRenderer(self.ct, glctx)
        if world_from_target is not None:
            self.world_from_target = validation.rigid_matrix(world_from_target, "XraySimulator world_from_target")
        elif self.ct is not None:
            self.world_from_target = table_placement(self.ct, self.ct_pose, self.target)
        else:
            lo, hi = self.target.plate_bounds_mm()
            m = np.eye(4)
            m[:3, :3] = np.column_stack([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
            m[:3, 3] = np.array([0.0, -100.0, 0.0]) - m[:3, :3] @ np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, 0.0])
            self.world_from_target = m
        self._subsamples_ideal, self._centres_ideal = self._undistortion_maps()

    def release(self):
        """Free the CT's GPU resources."""
        if self.renderer is not None:
            self.renderer.release()
            self.renderer = None

    # ---- geometry ---------------------------------------------------------------------------

    def _undistortion_maps(self):
        """Ideal (pinhole) detector coordinates of every sample point of every distorted pixel:
        ((rows, columns, S², 2), (rows, columns, 2) at the pixel centres)."""
        s = self.supersampling
        h, w = self.carm.shape
        offsets = (np.arange(s) + 0.5) / s
        jj, ii = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
        oy, ox = np.meshgrid(offsets, offsets, indexing="ij")
        u = ii[..., None] + ox.ravel()[None, None, :]
        v = jj[..., None] + oy.ravel()[None, None, :]
        pts = np.stack([u, v], axis=-1).reshape(-1, 2)
        ideal = self.distortion.undistort_points(pts, self.carm).reshape(h, w, s * s, 2)
        centres = self.distortion.undistort_points(np.stack([ii + 0.5, jj + 0.5], axis=-1).reshape(-1, 2),
                                                   self.carm).reshape(h, w, 2)
        return ideal, centres

    def carm_for(self, spec: ViewSpec) -> CArm:
        """The C-arm of ``spec`` placed in the world (via :func:`glvol.carm.views.target_view`).

        For a lateral or a craniocaudal tilt alone this is glvol's ``carm_orientation(180° + lateral,
        −craniocaudal)`` with the detector turned by −90° (the tube below the table, the plate's lines
        along u); with both, craniocaudal is the outer rotation (target_view's order).
        """
        validation.instance(spec, "XraySimulator spec", ViewSpec)
        target_from_world = rigid_inverse(self.world_from_target)
        iso = target_from_world[:3, :3] @ np.asarray(spec.isocentre_mm) + target_from_world[:3, 3]
        r = rotation((0, 1, 0), spec.craniocaudal_deg) @ rotation((1, 0, 0), spec.lateral_deg)
        beam = r[:3, 2]
        s = iso[2] / beam[2]  # from the plate's front face z = 0 to the isocentre along the beam
        centre = iso - s * beam
        d = self.carm.source_to_isocentre_mm - s
        if not 0.0 < d < self.carm.source_to_detector_mm:
            raise ValidationError(f"XraySimulator: the plate is {d:.0f} mm from the source along the beam; it must "
                                  f"lie between the source and the detector ({self.carm.source_to_detector_mm:g} mm)")
        w = target_view(self.carm, spec.lateral_deg, spec.craniocaudal_deg, centre[:2], d, spec.spin_deg)
        return self.carm.with_world_from_carm(self.world_from_target @ w)

    def field_mask(self, spec: ViewSpec) -> np.ndarray:
        """(rows, columns) bool: pixel centres inside the circular field of ``spec``."""
        h, w = self.carm.shape
        radius = spec.field_fraction * min(w, h) / 2.0
        jj, ii = np.mgrid[0:h, 0:w]
        return (ii + 0.5 - w / 2.0) ** 2 + (jj + 0.5 - h / 2.0) ** 2 <= radius ** 2

    # ---- the image ----------------------------------------------------------------------------

    def _analytic_transmission(self, view: CArm, spec: ViewSpec, plate=None) -> np.ndarray:
        """mean over each pixel's sample points of exp(−L_target − L_instruments), (rows, columns); ``plate``
        (target-frame rays -> line integral, as :func:`target_line_integral`) replaces the bead target."""
        plate = (lambda o, d, n, e: target_line_integral(self.target, o, d, n, e)) if plate is None else plate
        h, w = self.carm.shape
        target_from_world = rigid_inverse(self.world_from_target)
        out = np.empty((h, w))
        for r0 in range(0, h, ROWS_PER_CHUNK):
            uv = self._subsamples_ideal[r0:r0 + ROWS_PER_CHUNK]
            origins, directions, lengths = view.rays_at(uv[..., 0], uv[..., 1])
            o_t = origins @ target_from_world[:3, :3].T + target_from_world[:3, 3]
            d_t = directions @ target_from_world[:3, :3].T
            total = plate(o_t, d_t, lengths, self.energy_kev)
            for x in spec.instruments():
                total += x.line_integral(origins, directions, lengths, self.energy_kev)
            out[r0:r0 + ROWS_PER_CHUNK] = np.exp(-total).mean(axis=-1)
        return out

    def _ct_line_integral(self, view: CArm) -> np.ndarray:
        """The CT's DRR at the ideal positions of the distorted pixel centres, (rows, columns)."""
        import cv2

        if self.renderer is None:
            return np.zeros(self.carm.shape)
        pinhole = self.renderer.render(view, self.ct_pose).line_integral.astype(np.float32)
        c = self._centres_ideal.astype(np.float32) - 0.5  # CArm -> array coordinates
        return cv2.remap(pinhole, c[..., 0], c[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).astype(
            np.float64)

    def _beads(self, view: CArm, spec: ViewSpec, field_mask: np.ndarray) -> dict:
        """Ground truth of the beads whose distorted centres lie on the detector."""
        beads = self.target.beads_mm()
        world = beads @ self.world_from_target[:3, :3].T + self.world_from_target[:3, 3]
        ideal = view.project(world)
        ok = np.all(np.isfinite(ideal), axis=1)
        image = np.full_like(ideal, np.nan)
        image[ok] = self.distortion.distort_points(ideal[ok], view)
        on = ok & (image[:, 0] >= 0) & (image[:, 0] <= view.width) & (image[:, 1] >= 0) & (image[:, 1] <= view.height)
        index = np.flatnonzero(on)
        depth = (world[index] @ view.source_from_world()[2, :3]) + view.source_from_world()[2, 3]
        radius = self.target.bead_radius_mm * view.intrinsics()[0, 0] / depth
        h, w = view.shape
        centre = np.array([w / 2.0, h / 2.0])
        field_radius = spec.field_fraction * min(w, h) / 2.0
        in_field = np.linalg.norm(image[index] - centre, axis=1) <= field_radius - radius
        origins, directions, lengths = view.rays_at(ideal[index, 0], ideal[index, 1])
        occluded = np.zeros(index.size, dtype=bool)
        crossed = np.zeros(index.size, dtype=bool)
        for x in spec.instruments():
            if isinstance(x, Probe):
                occluded |= x.line_integral(origins, directions, lengths, self.energy_kev) > OCCLUDED_LINE_INTEGRAL
            else:  # the needle: does it pass within a bead radius of the bead's centre ray?
                crossed |= cylinder_chord(origins, directions, x.start_mm, x.end_mm,
                                          x.radius_mm + self.target.bead_radius_mm, lengths) > 0.0
        return {"index": index.astype(np.int64), "ideal_px": ideal[index], "image_px": image[index],
                "radius_px": radius, "in_field": in_field, "occluded": occluded, "crossed": crossed,
                "visible": in_field & ~occluded & ~crossed}

    def simulate(self, spec: ViewSpec = None, noise: bool = True) -> SimulatedView:
        """The X-ray of ``spec`` (default the straight view at the world origin), with its ground truth."""
        spec = ViewSpec() if spec is None else validation.instance(spec, "XraySimulator.simulate spec", ViewSpec)
        view, image, line_integral, field_mask = self.render(spec, noise)
        return SimulatedView(image=image, line_integral=line_integral, field_mask=field_mask, carm=view,
                             distortion=self.distortion, target=self.target,
                             world_from_target=self.world_from_target.copy(), spec=spec,
                             beads=self._beads(view, spec, field_mask))

    def render(self, spec: ViewSpec, noise: bool = True, plate=None) -> tuple:
        """(C-arm, log image, noise-free line integral, field mask) of ``spec``; ``plate`` (target-frame rays ->
        line integral) puts another plate where the bead target is (the ChArUco peer, :mod:`glvol.carm.charuco`)."""
        import cv2

        validation.instance(spec, "XraySimulator.render spec", ViewSpec)
        view = self.carm_for(spec)
        transmission = self._analytic_transmission(view, spec, plate) * np.exp(-self._ct_line_integral(view))
        if self.blur_px > 0.0:
            transmission = cv2.GaussianBlur(transmission, (0, 0), self.blur_px, borderType=cv2.BORDER_REPLICATE)
        field_mask = self.field_mask(spec)
        with np.errstate(divide="ignore"):
            line_integral = np.where(field_mask, -np.log(np.maximum(transmission, 1e-300)), np.inf)
        if noise:
            image = simulate_xray(np.where(field_mask, line_integral, 1.0e3), i0=spec.i0, noise=True, log=True,
                                  seed=spec.seed)
        else:
            image = np.where(field_mask, line_integral, -np.log(0.5 / spec.i0))
        return view, image, line_integral, field_mask
