"""Lines through bead centres and their vanishing point (thesis 7.1: "a random sample consensus (RANSAC)
algorithm is applied to find the vanishing point of the pattern lines, and subsequently the lines").

**Lines** (:func:`find_lines`), on undistorted bead centres in pixels. A line hypothesis is the
line through a bead and one of its nearest neighbours closer than 2.3 pitches (5 or 10 mm
apart on the plate, so almost always on its own line); its consensus is the beads within
``tolerance_px`` of it. Because every neighbour pair is tried, the search is the exhaustive form
of RANSAC's sampling (n · 4 hypotheses, a few hundred, each scored against all points at once):
deterministic and complete. Sequentially, the hypothesis with the largest consensus among the
unused beads becomes a line (total least squares on its consensus, consensus refound, refit),
its beads are used up, and the search repeats until no hypothesis has ``min_beads`` beads. The
pattern's lines hold 10–30 beads in view and the next most populated directions (across the
lines, 12.5 mm apart, broken by empty positions and by the faces' parallax) far fewer, so the
lines come first and their beads are gone before a cross direction could gather any.

**The family** of pattern lines is the mode of the lines' directions (doubled angles weighted by
bead count), ±``family_deg``: lines converge to their vanishing point, a few degrees across the
image at the thesis's tilts, while cross lines are ≥ 60° away.

**Vanishing point** (:func:`vanishing_point`): RANSAC over all pairs of family lines — the pair's
intersection v, its consensus the lines whose direction points at v within three standard errors
of their fitted angle (σ_θ = σ / √Σ s², s the positions along the line) — then the homogeneous
least squares min Σ (ñ_k · v)² / σ_θk² over the consensus (lines in coordinates centred on the
image and scaled by its size; v stays finite or at infinity as the data say).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree  # at import: its first import costs seconds, not a stage's time

from .. import validation
from ..errors import TargetDecodeError

__all__ = ["Line", "find_lines", "line_family", "vanishing_point", "nearest_neighbour_pitch"]

#: Nearest neighbours of each bead that seed a line hypothesis.
NEIGHBOURS = 4
#: Farthest neighbour that seeds a hypothesis, in pitches (10 mm gaps are 2 pitches).
MAX_SEED_GAP = 2.3


@dataclass(frozen=True)
class Line:
    """A line through bead centres.

    Attributes
    ----------
    points : (k,) int64
        Indices of its beads into the input points, ordered along ``direction``.
    centroid : (2,) float64
    direction : (2,) float64
        Unit, with a positive x component (angle in (−90°, 90°]).
    rms_px : float
        RMS distance of its beads from the line.
    angle_sigma : float
        Standard error of its angle, radians.
    """

    points: np.ndarray
    centroid: np.ndarray
    direction: np.ndarray
    rms_px: float
    angle_sigma: float

    @property
    def normal(self) -> np.ndarray:
        return np.array([-self.direction[1], self.direction[0]])

    def homogeneous(self) -> np.ndarray:
        """(a, b, c) with a x + b y + c = 0 for its points, (a, b) the unit normal."""
        n = self.normal
        return np.array([n[0], n[1], -float(n @ self.centroid)])


def nearest_neighbour_pitch(points: np.ndarray) -> float:
    """The shortest common spacing of the beads: median of the nearest-neighbour distances within 25 % of their
    20th percentile (5 mm neighbours on a line; the lattice's step 1, :mod:`glvol.carm.lattice`)."""
    dist, _ = cKDTree(points).query(points, k=2)
    d = dist[:, 1]
    low = np.percentile(d, 20)
    return float(np.median(d[np.abs(d - low) <= 0.25 * low]))


def _fit(p: np.ndarray, sigma_floor: float):
    """Total least squares line through points (k, 2): (centroid, unit direction, rms, angle σ)."""
    c = p.mean(axis=0)
    _, s, vt = np.linalg.svd(p - c, full_matrices=False)
    d = vt[0] if vt[0][0] > 0 or (vt[0][0] == 0 and vt[0][1] > 0) else -vt[0]
    normal = np.array([-d[1], d[0]])
    resid = (p - c) @ normal
    rms = float(np.sqrt(np.mean(resid ** 2)))
    along = (p - c) @ d
    spread = float(np.sqrt(np.sum(along ** 2)))
    dof = max(len(p) - 2, 1)
    sigma = max(float(np.sqrt(np.sum(resid ** 2) / dof)), sigma_floor)
    return c, d, rms, sigma / max(spread, 1e-12)


def find_lines(points_px, tolerance_px: float = None, min_beads: int = 4, pitch_px: float = None) -> list:
    """Lines through bead centres by exhaustive sequential RANSAC (module docstring).

    Parameters
    ----------
    points_px : (n, 2) float
        Undistorted bead centres, pixels.
    tolerance_px : float, optional
        Largest distance of a bead from its line; default max(1 px, 0.12 pitch).
    min_beads : int, default 4
    pitch_px : float, optional
        Default :func:`nearest_neighbour_pitch`.

    Returns
    -------
    list of Line
        Most populated first.
    """
    p = validation.real_array(points_px, "find_lines points_px", "an (n, 2) array of bead centres").reshape(-1, 2)
    min_beads = validation.integer(min_beads, "find_lines min_beads", lo=3)
    if len(p) < min_beads:
        return []
    pitch = nearest_neighbour_pitch(p) if pitch_px is None else validation.number(
        pitch_px, "find_lines pitch_px", lo=0.0, lo_open=True, unit="px")
    tol = max(1.0, 0.12 * pitch) if tolerance_px is None else validation.number(
        tolerance_px, "find_lines tolerance_px", lo=0.0, lo_open=True, unit="px")
    k = min(NEIGHBOURS + 1, len(p))
    dist, nn = cKDTree(p).query(p, k=k)
    i = np.repeat(np.arange(len(p)), k - 1)
    j = nn[:, 1:].ravel()
    ok = dist[:, 1:].ravel() <= MAX_SEED_GAP * pitch
    pairs = np.unique(np.sort(np.stack([i[ok], j[ok]], axis=1), axis=1), axis=0)
    if pairs.size == 0:
        return []
    d = p[pairs[:, 1]] - p[pairs[:, 0]]
    normal = np.stack([-d[:, 1], d[:, 0]], axis=1) / np.linalg.norm(d, axis=1)[:, None]
    offset = -np.sum(normal * p[pairs[:, 0]], axis=1)
    near = np.abs(normal @ p.T + offset[:, None]) <= tol  # (hypotheses, points)
    free = np.ones(len(p), dtype=bool)
    lines = []
    while True:
        counts = near[:, free].sum(axis=1)
        best = int(np.argmax(counts))
        if counts[best] < min_beads:
            break
        members = np.flatnonzero(near[best] & free)
        for _ in range(2):  # refit, refind the consensus among the unused beads
            c, u, _, _ = _fit(p[members], 0.1)
            n_hat = np.array([-u[1], u[0]])
            members = np.flatnonzero(free & (np.abs((p - c) @ n_hat) <= tol))
            if members.size < 2:
                break
        if members.size < min_beads:
            near[best] = False
            continue
        c, u, rms, sigma = _fit(p[members], 0.1)
        members = members[np.argsort((p[members] - c) @ u)]
        lines.append(Line(points=members.astype(np.int64), centroid=c, direction=u, rms_px=rms, angle_sigma=sigma))
        free[members] = False
        near[:, members] = False
    return lines


def line_family(lines, family_deg: float = 12.0) -> list:
    """The lines within ±``family_deg`` of the bead-weighted mode of their directions (module docstring)."""
    validation.number(family_deg, "line_family family_deg", lo=0.0, hi=45.0, lo_open=True)
    if not lines:
        return []
    doubled = np.array([2.0 * np.arctan2(l.direction[1], l.direction[0]) for l in lines])
    weight = np.array([len(l.points) for l in lines], dtype=np.float64)
    width = 2.0 * np.radians(family_deg)
    score = [np.sum(weight * (np.abs(np.angle(np.exp(1j * (doubled - a)))) <= width)) for a in doubled]
    centre = doubled[int(np.argmax(score))]
    keep = np.abs(np.angle(np.exp(1j * (doubled - centre)))) <= width
    return [l for l, k in zip(lines, keep) if k]


def vanishing_point(lines, image_size, max_sigmas: float = 3.0, min_angle_deg: float = 0.05) -> tuple:
    """The common point of the lines (module docstring).

    Parameters
    ----------
    lines : list of Line
        One family (:func:`line_family`).
    image_size : (2,) float
        (width, height) of the image: the conditioning scale.
    max_sigmas : float, default 3
        A line is consistent with v when its direction misses v by at most this many of its angle σ …
    min_angle_deg : float, default 0.05
        … or by at most this angle.

    Returns
    -------
    v : (3,) float64
        Homogeneous pixel coordinates (v[2] ≈ 0: at infinity), unit norm.
    consistent : (k,) bool
        Lines of the consensus.

    Raises
    ------
    glvol.errors.TargetDecodeError
        Fewer than two lines, or no two lines that agree.
    """
    if len(lines) < 2:
        raise TargetDecodeError(f"no line pair: {len(lines)} line{'' if len(lines) == 1 else 's'} of beads found, a vanishing point needs two")
    size = validation.vector(image_size, "vanishing_point image_size", 2, lo=0.0, lo_open=True)
    scale = float(max(size))
    t = np.array([[1.0 / scale, 0.0, -size[0] / (2 * scale)], [0.0, 1.0 / scale, -size[1] / (2 * scale)],
                  [0.0, 0.0, 1.0]])  # conditioned from pixel coordinates
    h = np.array([l.homogeneous() for l in lines]) @ np.linalg.inv(t)  # lines in conditioned coordinates
    h /= np.linalg.norm(h[:, :2], axis=1)[:, None]
    c = np.array([np.append(l.centroid, 1.0) for l in lines]) @ t.T
    u = np.array([l.direction for l in lines])
    tol = np.maximum(max_sigmas * np.array([l.angle_sigma for l in lines]), np.radians(min_angle_deg))

    def misses(v):
        w = v[None, :2] - v[2] * c[:, :2]
        norm = np.linalg.norm(w, axis=1)
        sin = np.abs(u[:, 0] * w[:, 1] - u[:, 1] * w[:, 0]) / np.where(norm > 0, norm, 1.0)
        return np.arcsin(np.clip(sin, 0.0, 1.0))

    best, best_key = None, None
    for a in range(len(lines)):
        for b in range(a + 1, len(lines)):
            v = np.cross(h[a], h[b])
            if not np.any(v):
                continue
            v = v / np.linalg.norm(v)
            m = misses(v)
            ok = m <= tol
            key = (int(ok.sum()), -float(np.sum(np.minimum(m / tol, 1.0))))
            if best_key is None or key > best_key:
                best, best_key = ok, key
    if best is None or best.sum() < 2:
        raise TargetDecodeError(f"no line pair: none of the {len(lines)} lines of beads agree on a vanishing point")
    for _ in range(2):
        wgt = 1.0 / np.array([l.angle_sigma for l in lines])[best]
        _, _, vt = np.linalg.svd(h[best] * wgt[:, None])
        v = vt[-1]
        consistent = misses(v) <= tol
        if consistent.sum() < 2:
            break
        best = consistent
    v = np.linalg.inv(t) @ v
    return v / np.linalg.norm(v), best
