"""The VTK peer's runner: write the request, run the worker process, read its image and times back."""
from __future__ import annotations

import importlib.metadata
import importlib.util
import json
import os
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ...errors import GlvolError, SceneError
from .request import build_request

#: VTK selects its OpenGL window class at run time from this variable since 9.4.
VTK_WINDOW_VARIABLE = "VTK_DEFAULT_OPENGL_WINDOW"
VTK_EGL_WINDOW = "vtkEGLRenderWindow"
VTK_MIN_VERSION = (9, 4)
#: Seconds a worker may run before it is killed (a 512^2, 256^3 shaded frame takes ~1 s here).
WORKER_TIMEOUT_S = 600.0
#: Characters of the worker's stderr quoted in an error.
STDERR_TAIL = 3000


@dataclass
class VtkResult:
    """What the VTK peer returns.

    Attributes
    ----------
    image : (H, W, 4) float32
        Premultiplied RGBA over a transparent black background, row 0 = top (as glvol's);
        8-bit precision.
    times_ms : list of float
        Per-frame times after the warm-up frame, ms: ``repeats`` passes over the cameras.
    info : dict
        vtk version, GL renderer and version strings, window class, mapper and volume prop
        classes, the mapper's input ports, volume and mesh counts, mode, sample distance (mm),
        image size, camera count, repeats, specular power, depth peeling settings and the
        peels per frame, what was ignored, how frames were timed, read-back ms.
    """

    image: np.ndarray
    times_ms: list = field(default_factory=list)
    info: dict = field(default_factory=dict)


def vtk_version() -> tuple | None:
    """Installed VTK version as a tuple of ints, or None when VTK is not installed.

    Looks the package up without importing it (importing VTK loads its GL libraries into
    this process, which holds glvol's context).
    """
    if importlib.util.find_spec("vtkmodules") is None:
        return None
    try:
        text = importlib.metadata.version("vtk")
    except importlib.metadata.PackageNotFoundError:
        return (0,)  # importable but not a pip install (a source build): version unknown
    return tuple(int(p) for p in text.split(".")[:3] if p.isdigit())


def vtk_available() -> bool:
    """True when a VTK that can open an EGL window by name (>= 9.4) is installed."""
    version = vtk_version()
    return version is not None and (version == (0,) or version >= VTK_MIN_VERSION)


def render_vtk_scene(scene, cameras, sample_distance_mm: float, repeats: int = 1, shaded: bool = False,
                     mode: str = "composite", max_peels: int = None,
                     timeout_s: float = WORKER_TIMEOUT_S) -> VtkResult:
    """Render a glvol scene along a camera path with VTK in one worker process, and time it.

    Parameters
    ----------
    scene : Scene
        Volume leaves (at most ``MAX_VTK_INPUTS``) and leaves with visible surfaces, no CSG.
    cameras : list of Camera
        The camera path (e.g. :func:`glvol.bench.scenes.orbit_cameras`), one image size.
    sample_distance_mm : float, mm
        Ray step, the same for every ray and volume.
    repeats : int
        Passes over the camera path; one timed frame per camera and pass.
    shaded : bool
        Shade every volume (glvol's default :class:`~glvol.scene.Phong` where the leaf has
        none); leaves with ``shading`` are shaded either way.
    mode : {"composite", "mip"}
    max_peels : int, optional
        Dual depth peeling cap (default ``MAX_PEELS``).
    timeout_s : float, s

    Returns
    -------
    VtkResult
        ``image`` of ``cameras[0]``; ``times_ms`` of ``repeats * len(cameras)`` frames in
        order (pass 0: cameras 0, 1, ...); ``info`` as :class:`VtkResult` lists it.

    Raises
    ------
    PeerUnsupported
        The scene has something VTK cannot render (the message says what).
    SceneError
        Bad arguments or a sheared volume affine.
    GlvolError
        VTK is not installed, or the worker failed (the message quotes its stderr).
    """
    arrays, request = build_request(scene, cameras, sample_distance_mm, shaded, repeats, mode, max_peels)
    if not vtk_available():  # after the scene checks: PeerUnsupported holds whether VTK is installed or not
        raise GlvolError(f"VTK peer: VTK >= {'.'.join(map(str, VTK_MIN_VERSION))} is not installed "
                         f"(found {vtk_version()}); pip install 'glvol[bench]'")
    with tempfile.TemporaryDirectory(prefix="glvol-vtk-") as folder:
        folder = Path(folder)
        np.savez(folder / "arrays.npz", **arrays)
        (folder / "request.json").write_text(json.dumps(request))
        run_worker(folder, timeout_s)
        result = json.loads((folder / "result.json").read_text())
        image = np.load(folder / "image.npy")
    return VtkResult(image, result["times_ms"], result["info"])


def render_vtk(volumes, tfs, camera, sample_distance: float, shaded: bool = False, repeats: int = 5,
               phong=None, timeout_s: float = WORKER_TIMEOUT_S) -> VtkResult:
    """Render and time volumes (no placement of their own) from one camera: ``repeats`` frames.

    A thin call of :func:`render_vtk_scene` on a scene of one leaf per volume, shaded with
    ``phong`` (default glvol's Phong defaults) when ``shaded``.

    Parameters
    ----------
    volumes : list of Volume
    tfs : list of TransferFunction
        One per volume.
    camera : Camera
    sample_distance : float, mm
    shaded : bool
    repeats : int
        Timed frames after one warm-up frame.
    phong : Phong, optional
    timeout_s : float, s

    Returns
    -------
    VtkResult
    """
    from ...scene import Leaf, Phong, Scene

    volumes, tfs = list(volumes), list(tfs)
    if len(volumes) != len(tfs):
        raise SceneError(f"VTK peer: {len(volumes)} volumes but {len(tfs)} transfer functions")
    shading = (phong or Phong()) if shaded else None
    leaves = [Leaf(volume=v, transfer_function=tf, shading=shading, name=v.name) for v, tf in zip(volumes, tfs)]
    return render_vtk_scene(Scene(leaves), [camera], sample_distance, repeats=repeats, timeout_s=timeout_s)


def run_worker(folder, timeout_s: float = WORKER_TIMEOUT_S) -> None:
    """Run ``python -m glvol.bench.vtk_peer.worker folder``; raise GlvolError with its stderr on failure."""
    env = dict(os.environ)
    env[VTK_WINDOW_VARIABLE] = VTK_EGL_WINDOW
    package_root = str(Path(__file__).resolve().parents[3])  # the folder holding this glvol
    env["PYTHONPATH"] = os.pathsep.join([package_root, *filter(None, [env.get("PYTHONPATH")])])
    command = [sys.executable, "-m", f"{__package__}.worker", str(folder)]
    try:
        # cwd: ``-m`` puts the working folder first on sys.path; run where this glvol lives.
        proc = subprocess.run(command, env=env, cwd=package_root, capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired as exc:
        tail = (exc.stderr or b"")[-STDERR_TAIL:]
        tail = tail.decode(errors="replace") if isinstance(tail, bytes) else tail
        raise GlvolError(f"VTK peer worker ran past {timeout_s:.0f} s and was killed; stderr tail:\n{tail}") from None
    if proc.returncode != 0:
        raise GlvolError(f"VTK peer worker failed (exit status {proc.returncode}); stderr tail:\n"
                         f"{proc.stderr[-STDERR_TAIL:]}")
