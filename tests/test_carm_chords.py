"""Analytic line integrals of the target and the instruments against numeric integration (docs/carm.md)."""
import numpy as np
import pytest

from glvol.carm.chords import box_chord, cylinder_chord, sphere_chord
from glvol.carm.instruments import Needle, Probe
from glvol.carm.materials import ACRYLIC, STEEL
from glvol.carm.projector import target_line_integral
from glvol.carm.target import BeadTarget
from glvol.errors import ValidationError
from glvol.scene.transform import rotation, translation

TARGET = BeadTarget()
#: Midpoint rule with 4·10⁴ steps: over 40 mm a chord's two ends each cost at most half a step, 5e-4 mm.
STEPS = 40_000


def _numeric(inside, origins, directions, t0, t1, steps=STEPS):
    """∫ inside(p) dt over [t0, t1] by the midpoint rule, per ray: (n,) float."""
    t = t0 + (np.arange(steps) + 0.5) * (t1 - t0) / steps
    out = []
    for o, d in zip(origins, directions):
        p = o[None, :] + t[:, None] * d[None, :]
        out.append(np.sum(inside(p)) * (t1 - t0) / steps)
    return np.array(out)


def _rays(rng, n, towards, spread, start=(0.0, 0.0, -40.0)):
    o = np.tile(np.asarray(start, float), (n, 1))
    aim = np.asarray(towards, float) + rng.uniform(-spread, spread, (n, 3))
    d = aim - o
    return o, d / np.linalg.norm(d, axis=1, keepdims=True)


def test_sphere_box_and_cylinder_chords_match_numeric_integration():
    rng = np.random.default_rng(0)
    o, d = _rays(rng, 12, (0.0, 0.0, 0.0), 3.0)
    centre, r = np.array([0.3, -0.2, 0.5]), 2.0
    # the chord is the length of {t : |o + t d − c| ≤ r}; the tolerance is the midpoint rule's (STEPS)
    expected = _numeric(lambda p: np.linalg.norm(p - centre, axis=1) <= r, o, d, 20.0, 60.0)
    assert np.abs(sphere_chord(o, d, centre, r) - expected).max() < 1e-3
    assert np.count_nonzero(expected) >= 6  # half the rays hit
    lo, hi = np.array([-2.0, -1.5, -3.0]), np.array([2.5, 1.0, 4.0])
    expected = _numeric(lambda p: np.all((p >= lo) & (p <= hi), axis=1), o, d, 20.0, 60.0)
    assert np.abs(box_chord(o, d, lo, hi) - expected).max() < 1e-3
    a, b, rc = np.array([-3.0, -1.0, -1.0]), np.array([3.0, 1.5, 2.0]), 1.2

    def in_cylinder(p):
        axis = (b - a) / np.linalg.norm(b - a)
        s = (p - a) @ axis
        radial = np.linalg.norm((p - a) - s[:, None] * axis, axis=1)
        return (s >= 0) & (s <= np.linalg.norm(b - a)) & (radial <= rc)

    expected = _numeric(in_cylinder, o, d, 20.0, 60.0)
    assert np.abs(cylinder_chord(o, d, a, b, rc) - expected).max() < 1e-3
    assert np.count_nonzero(expected) >= 4


def test_chords_are_clipped_to_the_ray_segment_and_exact_through_the_centre():
    o, d = np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]])
    assert sphere_chord(o, d, (0, 0, 10), 2.0)[0] == pytest.approx(4.0, abs=1e-12)
    assert sphere_chord(o, d, (0, 0, 10), 2.0, length=np.array([9.0]))[0] == pytest.approx(1.0, abs=1e-12)
    assert sphere_chord(o, d, (0, 0, -10), 2.0)[0] == 0.0  # behind the source
    assert box_chord(o, d, (-1, -1, 5), (1, 1, 8))[0] == pytest.approx(3.0, abs=1e-12)
    assert box_chord(o, d, (1, -1, 5), (2, 1, 8))[0] == 0.0  # parallel to a face, outside its slab
    assert cylinder_chord(o, d, (0, 0, 4), (0, 0, 9), 0.5)[0] == pytest.approx(5.0, abs=1e-12)  # along its axis
    assert cylinder_chord(o, d, (-5, 0, 7), (5, 0, 7), 0.5)[0] == pytest.approx(1.0, abs=1e-12)  # across it


def _target_mu(p, near_beads):
    """μ of the target at points (m, 3), target frame: acrylic in the plate box, steel in the balls ``near_beads``."""
    lo, hi = TARGET.plate_bounds_mm()
    mu = np.where(np.all((p >= lo) & (p <= hi), axis=1), ACRYLIC.mu(), 0.0)
    for c in TARGET.beads_mm()[near_beads]:
        mu = np.where(np.linalg.norm(p - c, axis=1) <= TARGET.bead_radius_mm, STEEL.mu(), mu)
    return mu


def test_target_line_integral_matches_numeric_integration_of_the_plate_and_beads():
    rng = np.random.default_rng(1)
    bead = TARGET.beads_mm()
    # rays from a source below the plate towards random points near beads of both faces, up to 30° off the normal
    aims = bead[rng.choice(len(bead), 10)] + rng.uniform(-1.2, 1.2, (10, 3))
    source = aims + np.column_stack([rng.uniform(-250, 250, (10, 2)), np.full(10, -450.0)])
    d = (aims - source) / np.linalg.norm(aims - source, axis=1, keepdims=True)
    analytic = target_line_integral(TARGET, source, d)
    numeric = []
    for o, u in zip(source, d):  # integrate over the plate's slab z in [-T, 0] only: μ = 0 elsewhere
        t0, t1 = (-TARGET.thickness_mm - 0.1 - o[2]) / u[2], (0.1 - o[2]) / u[2]
        gap = bead - o
        distance = np.linalg.norm(gap - (gap @ u)[:, None] * u, axis=1)  # of every ball's centre from the ray
        near = np.flatnonzero(distance < 2 * TARGET.bead_radius_mm)
        numeric.append(_numeric(lambda p: _target_mu(p, near), o[None], u[None], t0, t1)[0])
    # the midpoint rule's ends: μ_steel · 1.5e-4 mm per chord end over ~12 mm (measured 2e-4 here and 2e-5 with
    # ten times the steps: the quadrature's error, not the chords')
    assert np.abs(analytic - np.array(numeric)).max() < 1e-3
    assert np.count_nonzero(analytic > ACRYLIC.mu() * 10.5) >= 5  # most rays cross a ball


def test_a_ray_through_a_ball_centre_has_its_diameter_of_extra_steel():
    centre = TARGET.beads_mm()[100]
    o, d = centre - np.array([0.0, 0.0, 30.0]), np.array([0.0, 0.0, 1.0])
    L = target_line_integral(TARGET, o[None], d[None])[0]
    expected = ACRYLIC.mu() * TARGET.thickness_mm + (STEEL.mu() - ACRYLIC.mu()) * 2 * TARGET.bead_radius_mm
    assert L == pytest.approx(expected, rel=1e-12)


def test_target_line_integral_refuses_rays_too_oblique_for_its_search():
    o, d = np.array([[0.0, 50.0, -5.0]]), np.array([[np.cos(0.1), 0.0, np.sin(0.1)]])
    with pytest.raises(ValidationError, match="off its normal"):
        target_line_integral(TARGET, o - 100 * d, d)


def test_probe_and_needle_line_integrals_are_mu_times_their_chords():
    probe = Probe(translation((5.0, 0.0, 100.0)) @ rotation((0, 0, 1), 30.0), (20.0, 20.0, 60.0))
    o, d = np.zeros((1, 3)), np.array([[0.05, 0.0, 1.0]]) / np.linalg.norm([0.05, 0.0, 1.0])
    local_o = (o - probe.world_from_probe[:3, 3]) @ probe.world_from_probe[:3, :3]
    local_d = d @ probe.world_from_probe[:3, :3]
    assert probe.line_integral(o, d)[0] == pytest.approx(STEEL.mu() * box_chord(local_o, local_d, (-10, -10, -30),
                                                                                 (10, 10, 30))[0])
    needle = Needle((-50.0, 0.0, 100.0), (50.0, 0.0, 100.0))
    assert needle.line_integral(np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]]))[0] == pytest.approx(
        STEEL.mu() * 2 * 0.635, rel=1e-12)
    with pytest.raises(ValidationError, match="must differ"):
        Needle((1, 2, 3), (1, 2, 3))
