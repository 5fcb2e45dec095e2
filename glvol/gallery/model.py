"""What a gallery shows, and how a choice of thumbnails becomes a scene (thesis 8.1-8.2, Figs. 8.1-8.5).

A gallery holds :class:`Source` volumes (a dataset name or a volume file), each analysed by
:func:`glvol.tf.analyze`, and :class:`Entry` thumbnails: one per initial TF, and one per useful
AND / OR pair of two registered volumes. An entry is a tuple of :class:`Layer`: one volume with
one 1D TF each, drawn by the multi-volume renderer as one volume leaf per layer, so an OR entry
is the renderer's own blend of intersecting volumes (thesis 3.2.3, equal to
:func:`glvol.tf.combine`'s OR). An AND entry is two layers of one AND group (``Layer.group``):
the scene gets a :class:`~glvol.scene.separable.SeparableGroup` and the ray kernel applies the
colour test per sample (glsl/lib/separable_tf.glsl, SeparableTF.evaluate's rule). A combination
keeps each AND entry's layers as a group of their own (not united with other entries' TFs).
:func:`and_volume` (the AND evaluated per voxel into a derived volume) remains for
``glvol bench gallery``'s reference render.

:class:`View` is what a request may change: the entries combined (the union of their TFs per
volume, :func:`union_tf`), an opacity scale and a colour for the combination, the view
direction and the image size. :func:`scene_text` writes the resulting scene as a TOML scene
file that ``glvol render`` accepts; :func:`build_scene` builds the same scene in memory, so a
served render and ``glvol render`` of the exported file give the same image.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np

from .. import validation
from ..errors import ValidationError
from ..scene.camera import Camera
from ..scene.io import BARE_KEY
from ..scene.material import Phong
from ..scene.scene import Leaf, Scene
from ..scene.separable import SIMILARITY, SeparableGroup
from ..scene.transfer import TransferFunction
from ..scene.volume import Volume
from ..tf.scene_table import scene_table

KINDS = ("initial", "or", "and")
#: Default view direction, degrees: azimuth about the up axis (z) from +y (anterior in the RAS patient frame,
#: so a patient is seen from the front), elevation above the horizontal.
AZIMUTH, ELEVATION = 20.0, 20.0
#: Thumbnail and render edges (pixels) a request may ask for.
MIN_SIZE, MAX_SIZE = 16, 1024
#: Largest opacity scale a combined TF may get (alpha is clipped to 1).
MAX_OPACITY_SCALE = 10.0


@dataclass(frozen=True)
class Source:
    """A volume of the gallery: its name in scene files and its ``[volumes.NAME]`` table (``dataset``/``path``)."""

    name: str
    table: dict


@dataclass(frozen=True)
class Layer:
    """One volume leaf of a render: a volume (a source's or a derived volume's name) and its 1D TF;
    ``group``: the AND group it belongs to (layers of one group are classified together), with its
    ``similarity`` (glvol/scene/separable.py)."""

    volume: str
    tf: TransferFunction
    group: str = None
    similarity: float = SIMILARITY


@dataclass(frozen=True)
class Entry:
    """A thumbnail: an id (a bare TOML key), a label, its kind, its layers and a line on where it came from."""

    id: str
    label: str
    kind: str
    layers: tuple
    info: str = ""
    color: tuple = (1.0, 1.0, 1.0)

    def to_json(self) -> dict:
        return {"id": self.id, "label": self.label, "kind": self.kind, "info": self.info,
                "color": _hex(self.color),
                "layers": [{"volume": l.volume, "name": l.tf.name, **scene_table(l.tf),
                            **({"group": l.group, "similarity": l.similarity} if l.group else {})}
                           for l in self.layers]}

    @classmethod
    def from_json(cls, d: dict) -> "Entry":
        layers = tuple(Layer(l["volume"], TransferFunction(np.asarray(l["points"], float), l.get("unit_distance"),
                                                           bool(l.get("relative", False)), name=l["name"]),
                             l.get("group"), l.get("similarity", SIMILARITY))
                       for l in d["layers"])
        return cls(d["id"], d["label"], d["kind"], layers, d.get("info", ""), parse_color(d.get("color", "#ffffff")))


@dataclass(frozen=True)
class View:
    """What one render shows: entries combined, their adjustment, the view and the image size.

    Parameters
    ----------
    entries : tuple of str
        Entry ids, at least one; their TFs are united per volume (:func:`union_tf`).
    opacity : float in (0, MAX_OPACITY_SCALE]
        Scale of every TF's alpha (clipped to 1).
    color : (3,) float in [0, 1] or None
        When given, every TF of the combination takes this colour.
    azimuth, elevation : float, degrees
        The view direction about the scene's centre (elevation in [-89, 89]).
    size : int in [MIN_SIZE, MAX_SIZE]
        Square image edge, pixels.
    step_factor : float > 0
        The renderer's sampling step in units of the smallest voxel edge.
    """

    entries: tuple
    opacity: float = 1.0
    color: tuple = None
    azimuth: float = AZIMUTH
    elevation: float = ELEVATION
    size: int = 128
    step_factor: float = 1.0

    def __post_init__(self):
        entries = self.entries
        if isinstance(entries, str) or not isinstance(entries, (list, tuple)) or not entries:
            raise ValidationError(f"entries must be a non-empty list of thumbnail ids, got {validation.shown(entries)}")
        for e in entries:
            if not isinstance(e, str):
                raise ValidationError(f"entries must be thumbnail ids (strings), got {validation.shown(e)}")
        object.__setattr__(self, "entries", tuple(dict.fromkeys(entries)))
        object.__setattr__(self, "opacity", validation.number(self.opacity, "opacity", lo=0.0, hi=MAX_OPACITY_SCALE,
                                                              lo_open=True))
        if self.color is not None:
            color = parse_color(self.color) if isinstance(self.color, str) else self.color
            object.__setattr__(self, "color", tuple(float(c) for c in validation.vector(color, "color", lo=0.0,
                                                                                         hi=1.0)))
        object.__setattr__(self, "azimuth", validation.number(self.azimuth, "azimuth", unit="degrees"))
        object.__setattr__(self, "elevation", validation.number(self.elevation, "elevation", lo=-89.0, hi=89.0,
                                                                unit="degrees"))
        object.__setattr__(self, "size", validation.integer(self.size, "size", lo=MIN_SIZE, hi=MAX_SIZE))
        object.__setattr__(self, "step_factor", validation.number(self.step_factor, "step_factor", lo=0.0,
                                                                  lo_open=True))

    @classmethod
    def from_request(cls, body) -> "View":
        """A View from a request's JSON object; unknown keys refused (with the known ones)."""
        if not isinstance(body, dict):
            raise ValidationError(f"the request body must be a JSON object, got {validation.shown(body)}")
        known = ("entries", "opacity", "color", "azimuth", "elevation", "size", "step_factor")
        unknown = sorted(set(body) - set(known))
        if unknown:
            raise ValidationError(f"unknown key(s) {unknown}; known: {list(known)}")
        if "entries" not in body:
            raise ValidationError("missing key 'entries': the ids of the thumbnails to combine")
        return cls(**body)


def parse_color(text) -> tuple:
    """``"#rrggbb"`` -> (r, g, b) in [0, 1]."""
    if not isinstance(text, str) or len(text) != 7 or text[0] != "#":
        raise ValidationError(f"color must be '#rrggbb', got {validation.shown(text)}")
    try:
        return tuple(int(text[i:i + 2], 16) / 255.0 for i in (1, 3, 5))
    except ValueError:
        raise ValidationError(f"color must be '#rrggbb' (hex digits), got {validation.shown(text)}") from None


def _hex(color) -> str:
    return "#" + "".join(f"{int(round(255 * float(c))):02x}" for c in color)


def union_tf(tfs, name: str) -> TransferFunction:
    """The union of 1D TFs of one volume: at each value the most opaque one's colour and opacity.

    A TF holds its end points' RGBA outside them (as the renderer reads it; initial TFs end
    transparent). Each TF's alpha is linear between its control points, so the upper envelope is linear between
    the union of every TF's points and the values where two of them cross; the result has its
    points there. Colours follow the TF on top (linearly interpolated between the points, as any
    TF's are). Disjoint initial TFs (the analysis's ranges never overlap) unite exactly.
    """
    tfs = list(tfs)
    units = {tf.unit_distance for tf in tfs}
    if len(units) > 1:
        raise ValidationError(f"union of {[tf.name for tf in tfs]}: their unit_distance differ ({sorted(map(str, units))})")
    if len(tfs) == 1:
        return replace_name(tfs[0], name)
    xs = np.unique(np.concatenate([tf.points[:, 0] for tf in tfs]))
    alpha = np.stack([tf.rgba(xs)[:, 3] for tf in tfs])
    crossings = []
    for k in range(len(xs) - 1):  # where two alpha lines cross inside (x_k, x_k+1)
        a0, a1 = alpha[:, k], alpha[:, k + 1]
        for i in range(len(tfs)):
            for j in range(i + 1, len(tfs)):
                d0, d1 = a0[i] - a0[j], a1[i] - a1[j]
                if d0 * d1 < 0:
                    crossings.append(xs[k] + (xs[k + 1] - xs[k]) * d0 / (d0 - d1))
    xs = np.unique(np.concatenate([xs, crossings])) if crossings else xs
    rgba = np.stack([tf.rgba(xs) for tf in tfs])  # (n, m, 4)
    # The TF on top at each point; on ties (e.g. all transparent at a range's end), the one on top
    # in the neighbouring intervals, so colours are not interpolated from a TF that is not shown.
    mids = np.concatenate([xs[:1], (xs[1:] + xs[:-1]) / 2, xs[-1:]])
    near = np.stack([tf.rgba(mids)[:, 3] for tf in tfs])
    top = np.argmax(rgba[:, :, 3] + 1e-9 * (near[:, :-1] + near[:, 1:]), axis=0)
    points = np.concatenate([xs[:, None], rgba[top, np.arange(len(xs))]], axis=1)
    return TransferFunction(points, tfs[0].unit_distance, name=name)


def replace_name(tf: TransferFunction, name: str) -> TransferFunction:
    return TransferFunction(tf.points.copy(), tf.unit_distance, tf.relative, name=name)


def adjusted(tf: TransferFunction, opacity: float, color) -> TransferFunction:
    """``tf`` with its alpha scaled by ``opacity`` (clipped to 1) and, when given, every point in ``color``."""
    p = tf.points.copy()
    p[:, 4] = np.minimum(p[:, 4] * opacity, 1.0)
    if color is not None:
        p[:, 1:4] = color
    return TransferFunction(p, tf.unit_distance, tf.relative, name=tf.name)


def combined_layers(entries: dict, view: View) -> list:
    """The layers of ``view``: the entries' layers, TFs united per volume, then adjusted. An AND
    entry's layers stay as they are, one group per entry (an AND group's TFs united with other TFs
    would classify something else)."""
    unknown = [e for e in view.entries if e not in entries]
    if unknown:
        raise ValidationError(f"unknown thumbnail id(s) {unknown}; this gallery has {len(entries)}: "
                              f"{', '.join(list(entries)[:12])}{' ...' if len(entries) > 12 else ''}")
    by_volume, grouped = {}, []
    for e in view.entries:
        for layer in entries[e].layers:
            if layer.group is not None:
                grouped.append(Layer(layer.volume, layer.tf, f"and_{e}", layer.similarity))
            else:
                by_volume.setdefault(layer.volume, []).append(layer.tf)
    layers = []
    for i, (volume, tfs) in enumerate(by_volume.items()):
        tf = union_tf(tfs, f"tf_{i}_{volume}")
        layers.append(Layer(volume, adjusted(tf, view.opacity, view.color)))
    for l in grouped:
        layers.append(Layer(l.volume, adjusted(l.tf, view.opacity, view.color), l.group, l.similarity))
    return layers


def view_camera(bounds, view: View) -> Camera:
    """A perspective camera framing ``bounds`` ((2, 3) mm) from ``view``'s azimuth and elevation (z up),
    at the distance :meth:`glvol.Scene.default_camera` takes (the bounding sphere fills the field of view)."""
    az, el = math.radians(view.azimuth), math.radians(view.elevation)
    d = np.array([math.sin(az) * math.cos(el), math.cos(az) * math.cos(el), math.sin(el)])  # az 0: the eye at +y
    lo, hi = np.asarray(bounds, float)
    center = (lo + hi) / 2
    radius = float(np.linalg.norm(hi - lo) / 2)
    fov_y = 30.0
    distance = radius / math.sin(math.radians(fov_y) / 2) * 1.05
    return Camera(tuple(float(x) for x in center + d * distance), tuple(float(x) for x in center), (0.0, 0.0, 1.0),
                  fov_y, width=view.size, height=view.size)


def volume_bounds(volumes) -> np.ndarray:
    """(2, 3) world box of all ``volumes`` (the same box for every thumbnail of a gallery)."""
    dummy = TransferFunction(np.array([[0.0, 0, 0, 0, 0], [1.0, 0, 0, 0, 0]]))
    return np.asarray(Scene([Leaf(volume=v, transfer_function=dummy, name=f"b{i}")
                             for i, v in enumerate(volumes)]).bounds())


def layer_groups(layers) -> dict:
    """AND groups of ``layers``: scene-file group name (``and_k``) -> (layer indices, similarity), in order."""
    groups = {}
    for i, l in enumerate(layers):
        if l.group is not None:
            groups.setdefault(l.group, ([], l.similarity))[0].append(i)
    return {f"and_{k}": g for k, g in enumerate(groups.values())}


def build_scene(layers, volumes: dict) -> Scene:
    """The scene of ``layers``: one shaded volume leaf each, their AND groups, one headlight, black
    background (as :func:`scene_text`)."""
    leaves = [Leaf(volume=volumes[l.volume], transfer_function=l.tf, shading=Phong(), name=f"layer_{i}")
              for i, l in enumerate(layers)]
    groups = [SeparableGroup([leaves[i] for i in members], "and", similarity, name=name)
              for name, (members, similarity) in layer_groups(layers).items()]
    return Scene(leaves, name="gallery", separable=groups)


def scene_text(layers, sources: dict, camera: Camera, step_factor: float, title: str = "gallery") -> str:
    """A TOML scene file of ``layers`` (``sources``: volume name -> its ``[volumes]`` table) that ``glvol render``
    renders to the image :func:`build_scene` and ``camera`` give."""
    name = title if BARE_KEY.match(title) else "gallery"
    out = [f"# glvol gallery: {title}", f"name = {json.dumps(name)}", "",
           "[camera]",
           f"eye = {json.dumps([float(x) for x in camera.eye])}",
           f"target = {json.dumps([float(x) for x in camera.target])}",
           f"up = {json.dumps([float(x) for x in camera.up])}",
           f"fov_y = {json.dumps(float(camera.fov_y))}", "",
           "[render]", f"step_factor = {json.dumps(float(step_factor))}",
           f"width = {camera.width}", f"height = {camera.height}", ""]
    used = list(dict.fromkeys(l.volume for l in layers))
    for v in used:
        out.append(f"[volumes.{v}]")
        out += [f"{k} = {json.dumps(x)}" for k, x in sources[v].items()]
        out.append("")
    for i, l in enumerate(layers):
        out.append(f"[transfer_functions.layer_{i}]")
        out += [f"{k} = {json.dumps(x)}" for k, x in scene_table(l.tf).items()]
        out.append("")
    for i, l in enumerate(layers):
        out += [f"[objects.layer_{i}]", f"volume = {json.dumps(l.volume)}",
                f"transfer_function = \"layer_{i}\"", "shading = true", ""]
    for name, (members, similarity) in layer_groups(layers).items():
        out += [f"[separable.{name}]", f"leaves = {json.dumps([f'layer_{i}' for i in members])}", 'op = "and"',
                f"similarity = {json.dumps(float(similarity))}", ""]
    return "\n".join(out)


def and_volume(separable, volumes, name: str):
    """The AND of ``separable`` evaluated per voxel (float64, :meth:`glvol.tf.SeparableTF.evaluate`) as a
    derived volume of the combined opacity, with its linear TF and the mean colour of the visible voxels.

    Returns (Volume, TransferFunction). The derived volume is on the first volume's grid. Only the
    voxels where every TF is opaque go through the evaluation (elsewhere AND is transparent).
    """
    from ..tf.homogeneity import classified

    data = [v.data for v in volumes]
    mask = classified(separable, volumes)
    alpha = np.zeros(data[0].shape, np.float32)
    color = np.array(separable.transfer_functions[0].points[0, 1:4], float)
    if mask.any():
        samples = np.stack([d[mask] for d in data], axis=-1).astype(np.float64)
        rgba = separable.evaluate(samples)
        alpha[mask] = rgba[:, 3]
        color = (rgba[:, :3] * rgba[:, 3:]).sum(axis=0) / rgba[:, 3].sum()
    top = float(alpha.max()) or 1.0
    derived = Volume(alpha, object_from_voxel=volumes[0].object_from_voxel, name=name,
                     patient_frame=volumes[0].patient_frame)
    tf = TransferFunction(np.array([[0.0, *color, 0.0], [top, *color, top]]),
                          separable.transfer_functions[0].unit_distance, name=name)
    return derived, tf
