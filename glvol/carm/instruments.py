"""Instruments in a simulated X-ray: an ultrasound-probe-like metal box and a biopsy needle (thesis Fig. 7.3).

"Some spheres may be occluded by medical instruments, e.g., an ultrasound sensor" — the images
of Fig. 7.3 were taken during prostate biopsies, with the biopsy needle and the head of the
transrectal ultrasound probe in view. Both are homogeneous solids here, projected exactly by
their chord lengths (:mod:`glvol.carm.chords`):

* :class:`Probe` — an oriented box, steel by default: 20 mm of steel attenuate by e^−19, so the
  beads behind it are lost (the detector counts nothing), as behind a transducer's metal parts;
* :class:`Needle` — a steel cylinder, 18 G (1.27 mm across) by default: a thin line about as
  dark as a bead, that crosses beads and lines.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import validation
from ..drr.attenuation import DEFAULT_EFFECTIVE_KEV
from ..errors import ValidationError
from .chords import box_chord, cylinder_chord
from .materials import STEEL, XrayMaterial

__all__ = ["Probe", "Needle"]


@dataclass(frozen=True, eq=False)
class Probe:
    """A box of ``material`` placed by ``world_from_probe`` (box centred on its frame's origin).

    Parameters
    ----------
    world_from_probe : (4, 4) float
        Rigid placement of the box's centre and axes.
    size_mm : (3,) float, mm
        Edge lengths along the box's axes.
    material : XrayMaterial, default STEEL
    """

    world_from_probe: np.ndarray
    size_mm: tuple = (20.0, 20.0, 60.0)
    material: XrayMaterial = field(default=STEEL)

    def __post_init__(self):
        m = validation.rigid_matrix(self.world_from_probe, "Probe world_from_probe")
        size = validation.vector(self.size_mm, "Probe size_mm", 3, lo=0.0, lo_open=True)
        validation.instance(self.material, "Probe material", XrayMaterial)
        object.__setattr__(self, "world_from_probe", m)
        object.__setattr__(self, "size_mm", tuple(float(s) for s in size))

    def line_integral(self, origins, directions, length=None, energy_kev: float = DEFAULT_EFFECTIVE_KEV):
        """μ · chord of world rays (unit directions) through the box, (...) float64."""
        m = self.world_from_probe
        o = (np.asarray(origins, dtype=np.float64) - m[:3, 3]) @ m[:3, :3]  # probe frame
        d = np.asarray(directions, dtype=np.float64) @ m[:3, :3]
        half = np.asarray(self.size_mm) / 2.0
        return self.material.mu(energy_kev) * box_chord(o, d, -half, half, length)

    def to_dict(self) -> dict:
        return {"kind": "probe", "world_from_probe": self.world_from_probe.tolist(), "size_mm": list(self.size_mm),
                "material": self.material.name}


@dataclass(frozen=True, eq=False)
class Needle:
    """A solid cylinder of ``material`` from ``start_mm`` to ``end_mm`` (world), ``radius_mm`` thick.

    Parameters
    ----------
    start_mm, end_mm : (3,) float, mm
        Centres of the two end faces (the tip and the hub end).
    radius_mm : float, default 0.635 (18 G)
    material : XrayMaterial, default STEEL
    """

    start_mm: tuple
    end_mm: tuple
    radius_mm: float = 0.635
    material: XrayMaterial = field(default=STEEL)

    def __post_init__(self):
        a = validation.vector(self.start_mm, "Needle start_mm", 3)
        b = validation.vector(self.end_mm, "Needle end_mm", 3)
        if not np.linalg.norm(b - a) > 0.0:
            raise ValidationError(f"Needle: start_mm and end_mm must differ, both are {a.tolist()}")
        r = validation.number(self.radius_mm, "Needle radius_mm", lo=0.0, lo_open=True, unit="mm")
        validation.instance(self.material, "Needle material", XrayMaterial)
        object.__setattr__(self, "start_mm", tuple(float(v) for v in a))
        object.__setattr__(self, "end_mm", tuple(float(v) for v in b))
        object.__setattr__(self, "radius_mm", r)

    def line_integral(self, origins, directions, length=None, energy_kev: float = DEFAULT_EFFECTIVE_KEV):
        """μ · chord of world rays (unit directions) through the needle, (...) float64."""
        return self.material.mu(energy_kev) * cylinder_chord(origins, directions, self.start_mm, self.end_mm,
                                                             self.radius_mm, length)

    def to_dict(self) -> dict:
        return {"kind": "needle", "start_mm": list(self.start_mm), "end_mm": list(self.end_mm),
                "radius_mm": self.radius_mm, "material": self.material.name}
