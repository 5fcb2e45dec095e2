"""Deterministic synthetic stand-ins for the real datasets of :mod:`glvol.datasets`.

Every function here is a pure function of its arguments: the same call gives
bit-identical arrays (the only noise comes from generators with fixed seeds).
Value ranges are realistic so that transfer functions written for the real data
work on the phantoms too.

Volumes are centred on the origin (``object_from_voxel`` maps the middle of the
grid to (0, 0, 0)). Anatomical phantoms use RAS axes like NIfTI and the MNI
templates: i -> +x patient right, j -> +y anterior, k -> +z superior.
Anatomy is sized to the field of view, so a small grid still holds a whole
chest or head; shell thicknesses are in mm, widened to at least about 1.5
voxels so they never vanish on coarse grids.

Meshes are closed, consistently oriented 2-manifolds in mm that
:class:`glvol.scene.Mesh` accepts.
"""
from __future__ import annotations

import numpy as np

from .errors import SceneError

__all__ = [
    "CHEST_LABELS", "TOTALSEG_IDS", "LIVER_LABELS", "BRAIN_LABELS", "chest_ct", "labels", "head_ct", "mr_brain", "liver",
    "sphere_shells", "blobs", "vessel_tree", "screw", "tumor", "phantom_volume", "phantom_mesh",
    "PHANTOM_VOLUMES", "PHANTOM_MESHES",
]

#: Label values of :func:`labels` (and the tissue classes behind :func:`chest_ct`).
CHEST_LABELS = {
    "background": 0, "soft_tissue": 1, "fat": 2, "lung_right": 3, "lung_left": 4, "heart": 5,
    "aorta": 6, "spine": 7, "ribs": 8, "sternum": 9, "liver": 10, "intervertebral_disc": 11, "spinal_cord": 12,
}
#: TotalSegmentator v2 ids (diffdrr ``structures.csv``) that :func:`labels` uses by default, so code
#: written against the real ``chest_labels`` mask works on the phantom. Unlabelled soft tissue, fat and
#: discs are 0 there, as in the real mask. Vertebrae are numbered from T1 (43) downwards by level, ribs
#: ``rib_left_1`` (92) / ``rib_right_1`` (104) downwards.
TOTALSEG_IDS = {
    "liver": 5, "lung_upper_lobe_left": 10, "lung_lower_lobe_left": 11, "lung_upper_lobe_right": 12,
    "lung_middle_lobe_right": 13, "lung_lower_lobe_right": 14, "vertebrae_L5": 27, "vertebrae_T1": 43,
    "vertebrae_C1": 50, "heart": 51, "aorta": 52, "spinal_cord": 79, "rib_left_1": 92, "rib_right_1": 104,
    "sternum": 116,
}
#: HU assigned to each chest label by :func:`chest_ct` (before the seeded texture).
CHEST_HU = {0: -1000, 1: 40, 2: -100, 3: -800, 4: -800, 5: 50, 6: 45, 7: 700, 8: 900, 9: 700, 10: 60, 11: 80,
            12: 35}
#: Values of :func:`liver`, matching CGAL's liver.inr.gz.
LIVER_LABELS = {"background": 0, "lesion": 85, "adjacent_organ": 127, "liver": 255}
#: Labels of ``mr_brain(tissue="labels")``: lobes, odd = right hemisphere, even = left.
BRAIN_LABELS = {
    "frontal_r": 1, "frontal_l": 2, "parietal_r": 3, "parietal_l": 4,
    "temporal_r": 5, "temporal_l": 6, "occipital_r": 7, "occipital_l": 8,
}

_SEED = 20241212  # fixed seed of every texture: phantoms are deterministic


# ---- grid helpers ------------------------------------------------------------------


def _shape3(shape, what) -> tuple:
    try:
        s = tuple(int(v) for v in shape)
    except TypeError:
        s = (int(shape),) * 3
    if len(s) != 3 or min(s) < 2:
        raise SceneError(f"{what}: shape must be 3 integers >= 2, got {shape!r}")
    return s


def _spacing3(spacing, what) -> np.ndarray:
    sp = np.broadcast_to(np.asarray(spacing, dtype=np.float64), (3,)).copy()
    if not np.all(np.isfinite(sp)) or np.any(sp <= 0):
        raise SceneError(f"{what}: spacing must be 3 positive finite mm values, got {spacing!r}")
    return sp


def _grid(shape, spacing):
    """Broadcastable mm coordinates (x, y, z) of voxel centres, centred on 0, and the affine."""
    n = np.asarray(shape)
    centre = (n - 1) / 2.0 * spacing
    axes = [np.arange(n[k], dtype=np.float64) * spacing[k] - centre[k] for k in range(3)]
    x = axes[0][:, None, None]
    y = axes[1][None, :, None]
    z = axes[2][None, None, :]
    affine = np.diag([spacing[0], spacing[1], spacing[2], 1.0])
    affine[:3, 3] = -centre
    half = n / 2.0 * spacing  # half field of view, mm
    return x, y, z, affine, half


def _ellipsoid(x, y, z, centre, axes):
    """rho = ellipsoid 'radius' (1 on the surface) and the depth inside it along the ray from its centre, mm."""
    dx, dy, dz = x - centre[0], y - centre[1], z - centre[2]
    rho = np.sqrt((dx / axes[0]) ** 2 + (dy / axes[1]) ** 2 + (dz / axes[2]) ** 2)
    dist = np.sqrt(dx**2 + dy**2 + dz**2)
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = np.where(rho > 1e-9, dist * (1.0 / np.maximum(rho, 1e-9) - 1.0), min(axes))
    return rho, depth


def _texture(shape, sigma_vox, seed):
    """Smooth, zero-mean, unit-variance noise from a fixed seed."""
    from scipy.ndimage import gaussian_filter

    rng = np.random.default_rng(seed)
    t = gaussian_filter(rng.standard_normal(shape).astype(np.float32), sigma_vox, mode="wrap")
    std = float(t.std())
    return t / std if std > 0 else t


def _volume(data, affine, name):
    from .scene import Volume

    return Volume(data, object_from_voxel=affine, name=name)


# ---- chest ---------------------------------------------------------------------------


def _chest_labels(shape, spacing, totalseg=False):
    x, y, z, affine, half = _grid(shape, spacing)
    s = min(half[0], half[1]) / 180.0  # anatomy designed for a 360 mm field of view
    X, Y = x / s, y / s  # reference-frame in-plane mm
    t = np.broadcast_to(z / half[2], (1, 1, shape[2]))  # -1 inferior .. +1 superior
    vox = float(max(spacing[:2])) / s
    L = np.zeros(shape, dtype=np.uint8)

    body = (X / 165.0) ** 2 + (Y / 115.0) ** 2 <= 1.0
    body = np.broadcast_to(body, shape)
    fat_t = max(12.0, 1.5 * vox)
    inner = (X / (165.0 - fat_t)) ** 2 + (Y / (115.0 - fat_t)) ** 2 <= 1.0
    inner = np.broadcast_to(inner, shape)
    L[body] = CHEST_LABELS["fat"]
    L[inner] = CHEST_LABELS["soft_tissue"]

    # lungs: ellipsoids in (X, Y, t), apex near the top, diaphragm at t = -0.55
    for side, xc in (("lung_right", 70.0), ("lung_left", -70.0)):
        rho = ((X - xc) / 55.0) ** 2 + ((Y + 5.0) / 75.0) ** 2 + ((t - 0.2) / 0.78) ** 2
        L[(rho <= 1.0) & inner] = CHEST_LABELS[side]
    liver = ((X - 50.0) / 95.0) ** 2 + ((Y - 5.0) / 85.0) ** 2 + ((t + 0.95) / 0.5) ** 2 <= 1.0
    L[liver & inner] = CHEST_LABELS["liver"]
    heart = ((X + 20.0) / 55.0) ** 2 + ((Y - 30.0) / 45.0) ** 2 + ((t + 0.15) / 0.33) ** 2 <= 1.0
    L[heart] = CHEST_LABELS["heart"]
    aorta = np.broadcast_to(((X + 18.0) ** 2 + (Y + 45.0) ** 2 <= 12.0**2), shape) & (t < 0.45)
    L[aorta] = CHEST_LABELS["aorta"]
    arch = ((X + 5.0) / 25.0) ** 2 + ((Y + 10.0) / 40.0) ** 2 + ((t - 0.45) / 0.08) ** 2 <= 1.0
    L[arch] = CHEST_LABELS["aorta"]

    # spine: vertebral bodies with discs every 28 mm, a neural arch around the canal
    zmm = z / s
    disc = np.abs(((zmm + 14.0) % 28.0) - 14.0) < max(3.0, 0.75 * spacing[2] / s)
    vbody = np.broadcast_to((X**2 + (Y + 85.0) ** 2 <= 20.0**2), shape)
    r_canal = np.sqrt(X**2 + (Y + 117.0) ** 2)
    arch_ring = np.broadcast_to((r_canal >= 8.0) & (r_canal <= 8.0 + max(6.0, 1.5 * vox)), shape)
    spinous = np.broadcast_to((np.abs(X) <= max(4.0, 0.8 * vox)) & (Y < -125.0) & (Y > -145.0), shape)
    L[vbody] = CHEST_LABELS["spine"]
    L[(arch_ring | spinous) & ~np.broadcast_to(disc, shape)] = CHEST_LABELS["spine"]
    L[vbody & np.broadcast_to(disc, shape)] = CHEST_LABELS["intervertebral_disc"]
    L[np.broadcast_to(r_canal < 8.0, shape)] = CHEST_LABELS["spinal_cord"]

    # ribs: elliptical bands inside the muscle wall, sloping down anteriorly, every 26 mm
    rib_t = max(4.5, 0.8 * vox)
    d = np.sqrt((X / 140.0) ** 2 + (Y / 92.0) ** 2)
    band = np.broadcast_to(np.abs(d - 1.0) * 115.0 <= rib_t, shape)
    zr = zmm + 0.25 * Y  # rib planes tilt
    rib_planes = np.abs(((zr + 13.0) % 26.0) - 13.0) <= max(4.5, 0.8 * spacing[2] / s)
    ribs = band & rib_planes & np.broadcast_to(Y < 70.0, shape) & (np.abs(t) < 0.8)
    L[ribs] = CHEST_LABELS["ribs"]
    sternum = np.broadcast_to((np.abs(X) <= 16.0) & (Y >= 88.0) & (Y <= 88.0 + max(10.0, 1.5 * vox)), shape)
    L[sternum & (t > -0.5) & (t < 0.7)] = CHEST_LABELS["sternum"]
    L[~body] = CHEST_LABELS["background"]
    if not totalseg:
        return L, affine

    C = CHEST_LABELS
    T = np.zeros(shape, dtype=np.uint8)
    tb = np.broadcast_to(t, shape)
    T[L == C["lung_right"]] = TOTALSEG_IDS["lung_lower_lobe_right"]
    T[(L == C["lung_right"]) & (tb > 0.0)] = TOTALSEG_IDS["lung_middle_lobe_right"]
    T[(L == C["lung_right"]) & (tb > 0.45)] = TOTALSEG_IDS["lung_upper_lobe_right"]
    T[L == C["lung_left"]] = TOTALSEG_IDS["lung_lower_lobe_left"]
    T[(L == C["lung_left"]) & (tb > 0.15)] = TOTALSEG_IDS["lung_upper_lobe_left"]
    for name in ("liver", "heart", "aorta", "sternum", "spinal_cord"):
        T[L == C[name]] = TOTALSEG_IDS[name]
    # vertebrae by level: the top one is T1, ids decrease downwards (T1 43 ... L5 27)
    level = np.rint(np.broadcast_to(zmm, shape) / 28.0).astype(np.int64)
    top = int(np.rint(float(np.max(zmm)) / 28.0))
    vert = np.clip(TOTALSEG_IDS["vertebrae_T1"] - (top - level), TOTALSEG_IDS["vertebrae_L5"],
                   TOTALSEG_IDS["vertebrae_C1"])
    spine = L == C["spine"]
    T[spine] = vert[spine].astype(np.uint8)
    # ribs numbered 1..12 from the top plane down, left (-x) and right (+x)
    zr_b = np.broadcast_to(zr, shape)
    rib_no = np.rint(zr_b / 26.0).astype(np.int64)
    rib_no = np.clip(int(rib_no[ribs].max()) - rib_no if ribs.any() else 0, 0, 11)
    right = np.broadcast_to(X > 0, shape)
    rib = L == C["ribs"]
    T[rib & right] = (TOTALSEG_IDS["rib_right_1"] + rib_no[rib & right]).astype(np.uint8)
    T[rib & ~right] = (TOTALSEG_IDS["rib_left_1"] + rib_no[rib & ~right]).astype(np.uint8)
    return T, affine


def labels(shape=(128, 128, 64), spacing=(2.8, 2.8, 5.0), scheme="totalsegmentator"):
    """Chest organ label map (the anatomy behind :func:`chest_ct`).

    Parameters
    ----------
    shape : (3,) int
        Grid size (i, j, k) = (x right, y anterior, z superior).
    spacing : (3,) float, mm
    scheme : {"totalsegmentator", "tissue"}
        ``"totalsegmentator"`` (default): TotalSegmentator v2 ids as in the real
        ``chest_labels`` (diffdrr mask): lung lobes 10-14, liver 5, heart 51,
        aorta 52, vertebrae by level (T1 = 43 downwards), ribs 92-115, sternum
        116, spinal cord 79; soft tissue, fat and discs are 0. ``"tissue"``: the
        phantom's own tissue classes :data:`CHEST_LABELS` (0..12), body included.

    Returns
    -------
    glvol.scene.Volume
        uint8 labels.
    """
    if scheme not in ("totalsegmentator", "tissue"):
        raise SceneError(f"labels: scheme must be 'totalsegmentator' or 'tissue', got {scheme!r}")
    shape, spacing = _shape3(shape, "labels"), _spacing3(spacing, "labels")
    L, affine = _chest_labels(shape, spacing, totalseg=scheme == "totalsegmentator")
    return _volume(L, affine, "phantom:chest_labels")


def chest_ct(shape=(128, 128, 64), spacing=(2.8, 2.8, 5.0)):
    """Synthetic chest CT in Hounsfield units.

    Air -1000 outside the body, subcutaneous fat -100, muscle 40, lungs -800,
    heart 50, aorta 45, liver 60, vertebrae 700 with a 1200 HU cortex, ribs 900,
    sternum 700, discs 80; a seeded smooth texture (about 10 HU, 30 HU in the
    lungs) inside the body. RAS axes, centred on the origin.

    Parameters
    ----------
    shape : (3,) int
    spacing : (3,) float, mm

    Returns
    -------
    glvol.scene.Volume
        int16 HU in [-1000, 1300].
    """
    shape, spacing = _shape3(shape, "chest_ct"), _spacing3(spacing, "chest_ct")
    L, affine = _chest_labels(shape, spacing)
    lut = np.zeros(256, dtype=np.float32)
    for label, hu in CHEST_HU.items():
        lut[label] = hu
    hu = lut[L]
    # cortical bone: vertebra voxels next to non-bone get 1200 HU
    from scipy.ndimage import binary_erosion

    bone = L == CHEST_LABELS["spine"]
    cortex = bone & ~binary_erosion(bone, iterations=1)
    hu[cortex] = 1200.0
    tex = _texture(shape, 1.5, _SEED)
    lung = (L == CHEST_LABELS["lung_right"]) | (L == CHEST_LABELS["lung_left"])
    inside = L != 0
    hu += np.where(lung, 30.0, 10.0) * tex * inside
    np.clip(hu, -1000, 1300, out=hu)
    return _volume(np.rint(hu).astype(np.int16), affine, "phantom:chest_ct")


# ---- head ----------------------------------------------------------------------------


def _brain_geometry(x, y, z, half, spacing):
    """Shared head anatomy (RAS, mm). Returns masks and depths."""
    vox = float(max(spacing))
    a, b, c = 0.62 * half[0], 0.78 * half[1], 0.80 * half[2]  # head (scalp surface)
    centre = (0.0, 0.0, 0.12 * half[2])
    rho, depth = _ellipsoid(x, y, z, centre, (a, b, c))
    head = rho <= 1.0
    scalp_t = max(5.0, 1.5 * vox)
    skull_t = max(7.0, 2.0 * vox)
    csf_t = max(2.0, 0.75 * vox)
    skull = head & (depth >= scalp_t) & (depth < scalp_t + skull_t)
    diploe = skull & (np.abs(depth - (scalp_t + skull_t / 2)) < skull_t / 6)
    intracranial = head & (depth >= scalp_t + skull_t)
    brain_depth = depth - (scalp_t + skull_t + csf_t)
    # gyri: the cortex thickness and the white matter surface undulate
    r = np.sqrt(x**2 + y**2 + (z - centre[2]) ** 2) + 1e-9
    ux, uy, uz = x / r, y / r, (z - centre[2]) / r
    gyri = np.sin(9.0 * ux + 1.0) * np.sin(11.0 * uy) * np.sin(7.0 * uz + 0.5)
    sulci = np.maximum(0.0, np.sin(13.0 * ux) * np.sin(15.0 * uy + 0.3) * np.sin(11.0 * uz + 0.7))
    fold = max(6.0, 2.0 * vox) * np.sqrt(sulci)  # CSF-filled furrows into the cortex
    brain = intracranial & (brain_depth >= fold)
    gm_t = max(3.0, vox) + max(3.0, vox) * (0.5 + 0.5 * gyri)
    wm = brain & (brain_depth >= fold + gm_t)
    gm = brain & ~wm
    ventricles = np.zeros(np.broadcast_shapes(x.shape, y.shape, z.shape), dtype=bool)
    for sx in (-1.0, 1.0):
        rv, _ = _ellipsoid(x, y, z, (sx * 0.09 * a, 0.05 * b, centre[2] + 0.15 * c), (0.09 * a, 0.30 * b, 0.14 * c))
        ventricles |= rv <= 1.0
    ventricles &= brain
    sinus, _ = _ellipsoid(x, y, z, (0.0, 0.86 * b, centre[2] + 0.05 * c), (0.16 * a, 0.05 * b, 0.10 * c))
    sinus = (sinus <= 1.0) & head & (depth >= scalp_t)
    # neck below the head
    neck = (np.sqrt(x**2 + (y + 0.1 * b) ** 2) <= 0.55 * a) & (z < centre[2] - 0.6 * c)
    cspine = (np.sqrt(x**2 + (y + 0.25 * b) ** 2) <= 0.13 * a) & neck
    return dict(head=head, skull=skull, diploe=diploe, intracranial=intracranial, brain=brain,
                gm=gm, wm=wm, ventricles=ventricles, sinus=sinus, neck=neck & ~head, cspine=cspine & ~head,
                centre=centre, axes=(a, b, c))


def head_ct(shape=(128, 128, 96), spacing=(1.8, 1.8, 2.0)):
    """Synthetic head CT in Hounsfield units.

    Air -1000 outside, scalp 40, skull shell 1200 HU cortex with a 600 HU
    diploe, CSF 8, grey matter 40, white matter 28, ventricles 8, an air-filled
    frontal sinus, neck soft tissue with a 800 HU cervical spine; seeded 4 HU
    texture in soft tissue. RAS axes, centred on the origin.

    Parameters
    ----------
    shape : (3,) int
    spacing : (3,) float, mm

    Returns
    -------
    glvol.scene.Volume
        int16 HU in [-1000, 1300].
    """
    shape, spacing = _shape3(shape, "head_ct"), _spacing3(spacing, "head_ct")
    x, y, z, affine, half = _grid(shape, spacing)
    g = _brain_geometry(x, y, z, half, spacing)
    hu = np.full(shape, -1000.0, dtype=np.float32)
    hu[g["head"] | g["neck"]] = 40.0
    hu[g["intracranial"]] = 8.0
    hu[g["gm"]] = 40.0
    hu[g["wm"]] = 28.0
    hu[g["ventricles"]] = 8.0
    soft = hu > -999.0
    hu += 4.0 * _texture(shape, 1.5, _SEED + 1) * soft
    hu[g["skull"]] = 1200.0
    hu[g["diploe"]] = 600.0
    hu[g["cspine"]] = 800.0
    hu[g["sinus"]] = -1000.0
    np.clip(hu, -1000, 1300, out=hu)
    return _volume(np.rint(hu).astype(np.int16), affine, "phantom:head_ct")


_MR_TISSUES = ("t1", "gm", "wm", "labels")


def mr_brain(shape=(96, 116, 96), spacing=2.0, tissue="t1"):
    """Synthetic T1-weighted head MR, or its tissue maps, as uint8 (MNI-like).

    Parameters
    ----------
    shape : (3,) int
        Default: the MNI152 box at 2 mm.
    spacing : float or (3,) float, mm
    tissue : {"t1", "gm", "wm", "labels"}
        ``"t1"``: intensities like the MNI T1 template (background 0, scalp
        200, skull 30, CSF 45, grey matter 110, white matter 170, seeded
        texture). ``"gm"`` / ``"wm"``: smooth probability maps 0..255.
        ``"labels"``: grey matter split into 8 lobes (:data:`BRAIN_LABELS`),
        an AAL stand-in.

    Returns
    -------
    glvol.scene.Volume
        uint8, RAS axes, centred on the origin.
    """
    if tissue not in _MR_TISSUES:
        raise SceneError(f"mr_brain: tissue must be one of {_MR_TISSUES}, got {tissue!r}")
    shape, spacing = _shape3(shape, "mr_brain"), _spacing3(spacing, "mr_brain")
    x, y, z, affine, half = _grid(shape, spacing)
    g = _brain_geometry(x, y, z, half, spacing)
    name = f"phantom:mr_brain_{tissue}"
    if tissue in ("gm", "wm"):
        from scipy.ndimage import gaussian_filter

        p = gaussian_filter(g[tissue].astype(np.float32), 0.7)
        return _volume(np.rint(np.clip(p, 0, 1) * 255).astype(np.uint8), affine, name)
    if tissue == "labels":
        a, b, c = g["axes"]
        zc = z - g["centre"][2]
        yb = np.broadcast_to(y, shape)
        lobe = np.where(yb > 0.15 * b, 0, np.where(yb < -0.55 * b, 3, np.where(np.broadcast_to(zc, shape) > 0.0, 1, 2)))
        hemi = np.broadcast_to(x < 0, shape).astype(np.int64)  # 0 right (+x), 1 left
        lab = (2 * lobe + hemi + 1).astype(np.uint8)
        lab[~g["gm"]] = 0
        return _volume(lab, affine, name)
    v = np.zeros(shape, dtype=np.float32)
    v[g["head"] | g["neck"]] = 200.0
    v[g["skull"]] = 30.0
    v[g["diploe"]] = 140.0
    v[g["intracranial"]] = 45.0
    v[g["gm"]] = 110.0
    v[g["wm"]] = 170.0
    v[g["ventricles"]] = 45.0
    v[g["sinus"]] = 0.0
    v[g["cspine"]] = 90.0
    inside = v > 0
    v += 6.0 * _texture(shape, 1.0, _SEED + 2) * inside
    v = np.where(inside, np.clip(v, 1, 255), 0)
    return _volume(np.rint(v).astype(np.uint8), affine, name)


def liver(shape=(128, 112, 64), spacing=(2.2, 2.2, 2.6)):
    """Synthetic liver label image like CGAL's ``liver.inr.gz``.

    A wedge-shaped liver (255), an enclosed spherical lesion (85) and an
    adjacent gallbladder-like organ (127) touching its lower surface.

    Parameters
    ----------
    shape : (3,) int
    spacing : (3,) float, mm

    Returns
    -------
    glvol.scene.Volume
        uint8 with values {0, 85, 127, 255}.
    """
    shape, spacing = _shape3(shape, "liver"), _spacing3(spacing, "liver")
    x, y, z, affine, half = _grid(shape, spacing)
    a, b, c = 0.85 * half[0], 0.70 * half[1], 0.75 * half[2]
    rho, _ = _ellipsoid(x, y, z, (0.0, 0.0, 0.0), (a, b, c))
    wedge = z < 0.55 * c - 0.6 * c * (x / a)  # thinner towards +x: the left lobe
    L = np.zeros(shape, dtype=np.uint8)
    L[(rho <= 1.0) & wedge] = LIVER_LABELS["liver"]
    r_gb, _ = _ellipsoid(x, y, z, (-0.25 * a, 0.45 * b, -0.95 * c), (0.22 * a, 0.18 * b, 0.3 * c))
    L[(r_gb <= 1.0) & (L == 0)] = LIVER_LABELS["adjacent_organ"]
    r_les, _ = _ellipsoid(x, y, z, (-0.35 * a, -0.1 * b, 0.05 * c), (0.18 * a,) * 3)
    L[(r_les <= 1.0) & (L == LIVER_LABELS["liver"])] = LIVER_LABELS["lesion"]
    return _volume(L, affine, "phantom:liver")


# ---- test volumes ----------------------------------------------------------------------


def _cube(n, what):
    n = int(n)
    if n < 2:
        raise SceneError(f"{what}: n must be an integer >= 2, got {n!r}")
    u = (np.arange(n, dtype=np.float64) - (n - 1) / 2.0) / (n / 2.0)  # -1..1 across the grid
    affine = np.eye(4)
    affine[:3, 3] = -(n - 1) / 2.0
    return u[:, None, None], u[None, :, None], u[None, None, :], affine


def sphere_shells(n=64):
    """Three concentric Gaussian-profile spherical shells, float32 in [0, 1].

    Shells at radius 0.3, 0.55 and 0.8 of the half-width, peak values 1.0, 0.7
    and 0.4; 1 mm voxels, centred on the origin.

    Parameters
    ----------
    n : int
        Grid size n x n x n.

    Returns
    -------
    glvol.scene.Volume
    """
    x, y, z, affine = _cube(n, "sphere_shells")
    r = np.sqrt(x**2 + y**2 + z**2)
    w = max(0.05, 1.5 / n)
    v = np.zeros((n, n, n), dtype=np.float64)
    for radius, peak in ((0.3, 1.0), (0.55, 0.7), (0.8, 0.4)):
        v = np.maximum(v, peak * np.exp(-(((r - radius) / w) ** 2)))
    return _volume(np.clip(v, 0, 1).astype(np.float32), affine, "phantom:sphere_shells")


def blobs(n=64, seed=0, count=12):
    """Sum of smooth Gaussian blobs, float32 normalised to [0, 1] (max exactly 1).

    Parameters
    ----------
    n : int
        Grid size n x n x n, 1 mm voxels, centred on the origin.
    seed : int
        Seed of the blob positions, widths and amplitudes: same seed, same volume.
    count : int
        Number of blobs.

    Returns
    -------
    glvol.scene.Volume
    """
    x, y, z, affine = _cube(n, "blobs")
    if int(count) < 1:
        raise SceneError(f"blobs: count must be >= 1, got {count!r}")
    rng = np.random.default_rng(int(seed))
    centres = rng.uniform(-0.6, 0.6, size=(int(count), 3))
    sigmas = rng.uniform(0.08, 0.2, size=int(count))
    amps = rng.uniform(0.3, 1.0, size=int(count))
    v = np.zeros((n, n, n), dtype=np.float64)
    for (cx, cy, cz), s, a in zip(centres, sigmas, amps):
        v += a * np.exp(-((x - cx) ** 2 + (y - cy) ** 2 + (z - cz) ** 2) / (2 * s * s))
    v /= v.max()
    return _volume(v.astype(np.float32), affine, f"phantom:blobs_{seed}")


# ---- meshes ----------------------------------------------------------------------------


def _mesh(vertices, faces, name):
    from .scene import Mesh

    return Mesh(np.asarray(vertices, dtype=np.float64), np.asarray(faces, dtype=np.int64), name=name)


def tumor(radius=15.0, bumpiness=0.18, subdivisions=4):
    """A bumpy closed sphere (a lesion), mm, centred on the origin.

    Parameters
    ----------
    radius : float, mm
        Mean radius.
    bumpiness : float in [0, 0.5]
        Relative amplitude of the smooth radial bumps.
    subdivisions : int
        Icosphere subdivision level (4: 2562 vertices, 5120 triangles).

    Returns
    -------
    glvol.scene.Mesh
    """
    import trimesh

    if not radius > 0 or not 0 <= bumpiness <= 0.5:
        raise SceneError(f"tumor: need radius > 0 and 0 <= bumpiness <= 0.5, got {radius!r}, {bumpiness!r}")
    ico = trimesh.creation.icosphere(subdivisions=int(subdivisions), radius=1.0)
    u = np.asarray(ico.vertices, dtype=np.float64)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    f = (0.5 * np.sin(3.0 * u[:, 0] + 0.4) * np.sin(4.0 * u[:, 1] + 1.1)
         + 0.3 * np.sin(5.0 * u[:, 2] + 2.0 * u[:, 0])
         + 0.2 * np.cos(7.0 * u[:, 1] - 3.0 * u[:, 2]))
    r = radius * (1.0 + bumpiness * f)
    return _mesh(u * r[:, None], ico.faces, "phantom:tumor")


def screw(turns=8, major_radius=3.0, core_radius=2.2, pitch=1.25, head_radius=5.0, head_height=3.5,
          sections=64, rows_per_turn=16):
    """A bone screw: a threaded shaft with a conical tip and a round head (mm).

    The thread is a helical triangular profile, so rays crossing the shaft
    near its silhouette meet many surface layers (high depth complexity).
    The axis is +z; the tip is at z = 0.

    Parameters
    ----------
    turns : int
        Thread turns; shaft length = ``turns * pitch``.
    major_radius, core_radius : float, mm
        Thread crest and root radius.
    pitch : float, mm
    head_radius, head_height : float, mm
    sections : int
        Vertices around the axis.
    rows_per_turn : int
        Vertex rings per thread turn.

    Returns
    -------
    glvol.scene.Mesh
    """
    turns = int(turns)
    if turns < 1 or not 0 < core_radius < major_radius < head_radius or pitch <= 0 or head_height <= 0:
        raise SceneError(
            f"screw: need turns >= 1, 0 < core_radius < major_radius < head_radius, pitch > 0, head_height > 0; "
            f"got turns={turns}, radii={core_radius}, {major_radius}, {head_radius}, pitch={pitch}, "
            f"head_height={head_height}"
        )
    length = turns * pitch
    theta = np.linspace(0.0, 2 * np.pi, int(sections), endpoint=False)
    zs = np.linspace(0.0, length, turns * int(rows_per_turn) + 1)
    phase = zs[:, None] / pitch - theta[None, :] / (2 * np.pi)
    w = 1.0 - np.abs(2.0 * (phase - np.floor(phase)) - 1.0)  # triangular thread profile 0..1
    r = core_radius + (major_radius - core_radius) * w
    taper = np.clip(zs / pitch, 0.15, 1.0)[:, None]  # conical tip over the first turn
    r = r * taper
    rings_r = [*r]
    rings_z = [*zs]
    for zh, rh in ((length, head_radius), (length + 0.75 * head_height, head_radius),
                   (length + head_height, 0.8 * head_radius)):
        rings_r.append(np.full(len(theta), rh))
        rings_z.append(zh)
    rings_r = np.asarray(rings_r)
    rings_z = np.asarray(rings_z)
    m, s = rings_r.shape
    verts = np.stack([rings_r * np.cos(theta), rings_r * np.sin(theta), np.broadcast_to(rings_z[:, None], (m, s))],
                     axis=-1).reshape(-1, 3)
    i = np.arange(m - 1)[:, None]
    j = np.arange(s)[None, :]
    a = i * s + j
    b = i * s + (j + 1) % s
    c, d = a + s, b + s
    side = np.concatenate([np.stack([a, b, d], -1).reshape(-1, 3), np.stack([a, d, c], -1).reshape(-1, 3)])
    bottom = m * s
    top = m * s + 1
    verts = np.vstack([verts, [0.0, 0.0, -0.3 * pitch], [0.0, 0.0, length + head_height]])
    jj = np.arange(s)
    cap_b = np.stack([np.full(s, bottom), (jj + 1) % s, jj], -1)
    cap_t = np.stack([np.full(s, top), (m - 1) * s + jj, (m - 1) * s + (jj + 1) % s], -1)
    faces = np.concatenate([side, cap_b, cap_t])
    return _mesh(verts, faces, f"phantom:screw_{turns}")


def _tube(path, radii, sections):
    """Closed tube (capped) swept along a polyline with a parallel-transport frame."""
    path = np.asarray(path, dtype=np.float64)
    n = len(path)
    tan = np.gradient(path, axis=0)
    tan /= np.linalg.norm(tan, axis=1, keepdims=True)
    ref = np.array([0.0, 0.0, 1.0]) if abs(tan[0, 2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    normal = np.cross(tan[0], ref)
    normal /= np.linalg.norm(normal)
    normals = [normal]
    for k in range(1, n):
        v = normals[-1] - np.dot(normals[-1], tan[k]) * tan[k]
        normals.append(v / np.linalg.norm(v))
    N = np.asarray(normals)
    B = np.cross(tan, N)
    ang = np.linspace(0.0, 2 * np.pi, sections, endpoint=False)
    ring = path[:, None, :] + radii[:, None, None] * (
        np.cos(ang)[None, :, None] * N[:, None, :] + np.sin(ang)[None, :, None] * B[:, None, :])
    verts = np.vstack([ring.reshape(-1, 3), path[0], path[-1]])
    i = np.arange(n - 1)[:, None]
    j = np.arange(sections)[None, :]
    a = i * sections + j
    b = i * sections + (j + 1) % sections
    c, d = a + sections, b + sections
    side = np.concatenate([np.stack([a, b, d], -1).reshape(-1, 3), np.stack([a, d, c], -1).reshape(-1, 3)])
    jj = np.arange(sections)
    s0, s1 = n * sections, n * sections + 1
    cap0 = np.stack([np.full(sections, s0), (jj + 1) % sections, jj], -1)
    cap1 = np.stack([np.full(sections, s1), (n - 1) * sections + jj, (n - 1) * sections + (jj + 1) % sections], -1)
    return verts, np.concatenate([side, cap0, cap1])


def _rotate(v, axis, angle):
    axis = axis / np.linalg.norm(axis)
    return (v * np.cos(angle) + np.cross(axis, v) * np.sin(angle)
            + axis * np.dot(axis, v) * (1 - np.cos(angle)))


def vessel_tree(generations=2, trunk_radius=5.0, trunk_length=50.0, sections=20):
    """A branching vessel tree: one closed 2-manifold surface (mm).

    Curved, tapering tubes bifurcate at each end (branch angle 35 degrees,
    each generation turned 90 degrees about its parent, lengths x 0.75, radii
    x 0.75). Each tube is a closed capped sweep; children start inside their
    parent and the tubes are merged into one watertight surface with
    pymeshlab's exact boolean union, so the tree bounds a single region
    (overlapping separate tubes would not). The trunk starts at the origin and
    runs along +z.

    Parameters
    ----------
    generations : int
        Bifurcation levels (2: 1 + 2 + 4 = 7 tubes).
    trunk_radius, trunk_length : float, mm
    sections : int
        Vertices around each tube.

    Returns
    -------
    glvol.scene.Mesh

    Raises
    ------
    ImportError
        pymeshlab is not installed (``pip install pymeshlab``).
    """
    try:
        import pymeshlab
    except ImportError as exc:  # pragma: no cover - pymeshlab is a glvol dependency
        raise ImportError(f"vessel_tree needs pymeshlab for the union of its tubes: pip install pymeshlab ({exc})")
    generations = int(generations)
    if not 0 <= generations <= 4:
        raise SceneError(f"vessel_tree: generations must be 0..4, got {generations!r}")

    def bezier(p0, p1, p2, k):
        t = np.linspace(0.0, 1.0, k)[:, None]
        return (1 - t) ** 2 * p0 + 2 * (1 - t) * t * p1 + t**2 * p2

    tubes = []

    def grow(start, direction, side, length, r0, level):
        end = start + length * direction
        bend = _rotate(side, direction, 0.0) * 0.12 * length
        path = bezier(start, start + 0.5 * length * direction + bend, end, 16)
        r1 = r0 * 0.8
        tubes.append(_tube(path, np.linspace(r0, r1, len(path)), sections))
        if level >= generations:
            return
        tan = path[-1] - path[-2]
        tan /= np.linalg.norm(tan)
        child_side = np.cross(tan, side)
        child_side /= np.linalg.norm(child_side)
        for sign in (1.0, -1.0):
            d = _rotate(tan, child_side, sign * np.radians(35.0))
            # start well inside the parent so the child's cap is buried
            grow(end - 0.8 * r1 * tan, d, child_side, 0.75 * length, 0.75 * r1, level + 1)

    grow(np.zeros(3), np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]), float(trunk_length),
         float(trunk_radius), 0)
    ms = pymeshlab.MeshSet()
    for v, f in tubes:
        ms.add_mesh(pymeshlab.Mesh(v, f.astype(np.int32)))
    current = 0
    for k in range(1, len(tubes)):
        ms.generate_boolean_union(first_mesh=current, second_mesh=k)
        current = ms.current_mesh_id()
    m = ms.mesh(current)
    return _mesh(*_canonical_order(m.vertex_matrix(), m.face_matrix()), f"phantom:vessel_tree_{generations}")


def _canonical_order(vertices, faces):
    """Vertices sorted lexicographically and faces re-indexed, each face rotated to start at its
    smallest index (orientation kept), faces sorted: the same surface always gives the same
    arrays, whatever order the boolean union emitted it in (it may vary between runs)."""
    vertices = np.asarray(vertices, np.float64)
    order = np.lexsort(vertices.T[::-1])
    rank = np.empty(len(order), np.int64)
    rank[order] = np.arange(len(order))
    f = rank[np.asarray(faces, np.int64)]
    shift = np.argmin(f, axis=1)
    f = np.take_along_axis(f, (shift[:, None] + np.arange(3)) % 3, axis=1)
    return vertices[order], f[np.lexsort(f.T[::-1])]


# ---- dispatch ----------------------------------------------------------------------------

#: Phantom volumes by name; dataset names map to their stand-in.
PHANTOM_VOLUMES = {
    "chest_ct": chest_ct,
    "chest_labels": labels,
    "labels": labels,
    "head_ct": head_ct,
    "mr_brain": mr_brain,
    "mni_t1": lambda: mr_brain(tissue="t1"),
    "mni_gm": lambda: mr_brain(tissue="gm"),
    "mni_wm": lambda: mr_brain(tissue="wm"),
    "colin_t1": lambda: mr_brain(shape=(90, 108, 90), tissue="t1"),
    "aal": lambda: mr_brain(shape=(90, 108, 90), tissue="labels"),
    "liver": liver,
    "sphere_shells": sphere_shells,
    "blobs": blobs,
}

#: Phantom meshes by name.
PHANTOM_MESHES = {"vessel_tree": vessel_tree, "screw": screw, "tumor": tumor}


def phantom_volume(name: str):
    """The phantom volume for ``name`` (a phantom or a dataset name), default parameters.

    Raises
    ------
    KeyError
        No phantom for that name; the message lists the known ones.
    """
    try:
        make = PHANTOM_VOLUMES[name]
    except KeyError:
        raise KeyError(f"no phantom volume named {name!r}; known: {', '.join(PHANTOM_VOLUMES)}") from None
    return make()


def phantom_mesh(name: str):
    """The phantom mesh ``name`` ("vessel_tree", "screw", "tumor"), default parameters.

    Raises
    ------
    KeyError
        Unknown name; the message lists the known ones.
    """
    try:
        make = PHANTOM_MESHES[name]
    except KeyError:
        raise KeyError(f"no phantom mesh named {name!r}; known: {', '.join(PHANTOM_MESHES)}") from None
    return make()
