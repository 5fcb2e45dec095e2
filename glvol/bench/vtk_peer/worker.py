"""The VTK peer's worker process: builds VTK's pipeline from a request folder, renders and times it.

``python -m glvol.bench.vtk_peer.worker DIR`` reads ``DIR/request.json`` and
``DIR/arrays.npz`` (:func:`glvol.bench.vtk_peer.build_request`) and writes
``DIR/result.json`` and ``DIR/image.npy``. It is the only program of the peer that imports VTK.

Frame time: ``vtkRenderWindow.Render()`` followed by ``WaitForCompletion()`` (glFinish).
The scene is set up once in one worker; one warm-up frame (shader compile, texture
upload) at the first camera, then ``repeats`` passes over the camera path, one timed
frame per camera (``times_ms`` in that order); the camera is moved and the clipping range
reset outside the timed window. The image is the first camera's, read back after its
first timed frame (read-back timed separately, ``info["readback_ms"]``).

Depth peels: VTK does not report them; the worker counts how often each mesh's mapper
draws in a frame (once to initialise the peel depths, once per peel, the last peel being
the one that finds no fragment left, and once more to alpha-blend the rest when the cap
was reached) and reports ``info["depth_peels"]`` (per timed frame) and
``info["peel_cap_reached"]``.
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

from .runner import VTK_EGL_WINDOW, VTK_WINDOW_VARIABLE


class _ErrorLog:
    """Collects VTK ErrorEvents (VTK reports errors as events, not exceptions)."""

    def __init__(self):
        self.messages = []

    def watch(self, obj):
        obj.AddObserver("ErrorEvent", self._on_error)
        return obj

    def _on_error(self, obj, event):
        self.messages.append(f"{obj.GetClassName()}: {event}")

    def check(self, where: str):
        if self.messages:
            raise RuntimeError(f"VTK reported errors during {where}: {self.messages}; see the VTK messages above")


def _image_data(data, spacing):
    """vtkImageData holding ``data`` (i, j, k) as cell scalars, box [-0.5, n - 0.5] * spacing."""
    from vtkmodules.util.numpy_support import numpy_to_vtk
    from vtkmodules.vtkCommonDataModel import vtkImageData

    image = vtkImageData()
    nx, ny, nz = data.shape
    image.SetDimensions(nx + 1, ny + 1, nz + 1)
    image.SetSpacing(*spacing)
    image.SetOrigin(*(-0.5 * np.asarray(spacing)))
    scalars = numpy_to_vtk(np.ravel(data, order="F"), deep=True)  # VTK's cells run i fastest
    scalars.SetName("scalars")
    image.GetCellData().SetScalars(scalars)
    return image


def _volume_property(tf_points, unit_distance, phong):
    """Colour and opacity functions through the TF points, linear interpolation, Phong (a dict) or none."""
    from vtkmodules.vtkCommonDataModel import vtkPiecewiseFunction
    from vtkmodules.vtkRenderingCore import vtkColorTransferFunction, vtkVolumeProperty

    color = vtkColorTransferFunction()
    color.SetColorSpaceToRGB()
    color.ClampingOn()  # end colours hold outside the TF's values, as in glvol
    opacity = vtkPiecewiseFunction()
    opacity.ClampingOn()
    for value, r, g, b, alpha in tf_points:
        color.AddRGBPoint(value, r, g, b)
        opacity.AddPoint(value, alpha)
    prop = vtkVolumeProperty()
    prop.SetColor(color)
    prop.SetScalarOpacity(opacity)
    prop.SetScalarOpacityUnitDistance(unit_distance)  # alpha is the opacity of unit_distance mm
    prop.SetInterpolationTypeToLinear()
    if phong is not None:
        prop.ShadeOn()
        prop.SetAmbient(phong["ambient"])
        prop.SetDiffuse(phong["diffuse"])
        prop.SetSpecular(phong["specular"])
        prop.SetSpecularPower(phong["specular_power"])
    else:
        prop.ShadeOff()
    return prop


def _set_camera(vtk_camera, camera: dict) -> None:
    vtk_camera.SetPosition(*camera["eye"])
    vtk_camera.SetFocalPoint(*camera["target"])
    vtk_camera.SetViewUp(*camera["up"])
    vtk_camera.UseHorizontalViewAngleOff()
    vtk_camera.SetViewAngle(camera["fov_y"])  # vertical, as glvol's fov_y
    if camera["projection"] == "orthographic":
        vtk_camera.ParallelProjectionOn()
        vtk_camera.SetParallelScale(camera["ortho_height"] / 2)  # half height, mm
    else:
        vtk_camera.ParallelProjectionOff()


def _gl_strings(window) -> dict:
    strings = {}
    for line in window.ReportCapabilities().splitlines():
        for key, label in (("renderer", "OpenGL renderer string:"), ("gl_version", "OpenGL version string:")):
            if line.startswith(label):
                strings[key] = line[len(label):].strip()
    return strings


def _user_matrix(matrix):
    """vtkMatrix4x4 from a (4, 4) nested list / array (row-major, as VTK's DeepCopy reads it)."""
    from vtkmodules.vtkCommonMath import vtkMatrix4x4

    out = vtkMatrix4x4()
    out.DeepCopy(np.asarray(matrix, np.float64).ravel())
    return out


def _volume_prop(arrays, entries, sample_distance, mode, log):
    """One GPU ray cast mapper for all volumes (input port i = volume i) and the prop rendering it.

    Returns ``(mapper, prop)``: prop is the vtkVolume for one volume, a vtkMultiVolume
    holding one vtkVolume per port (own property and user matrix) for several.
    """
    from vtkmodules.vtkRenderingCore import vtkVolume
    from vtkmodules.vtkRenderingVolume import vtkMultiVolume
    from vtkmodules.vtkRenderingVolumeOpenGL2 import vtkOpenGLGPUVolumeRayCastMapper

    mapper = log.watch(vtkOpenGLGPUVolumeRayCastMapper())
    if len(entries) > mapper.GetNumberOfInputPorts():
        raise RuntimeError(f"{len(entries)} volumes but this VTK's mapper has "
                           f"{mapper.GetNumberOfInputPorts()} input ports")
    if mode == "mip":
        mapper.SetBlendModeToMaximumIntensity()
    else:
        mapper.SetBlendModeToComposite()
    mapper.AutoAdjustSampleDistancesOff()
    mapper.LockSampleDistanceToInputSpacingOff()
    mapper.SetSampleDistance(sample_distance)  # mm: the user matrices are rigid
    mapper.SetImageSampleDistance(1.0)  # one ray per pixel
    mapper.UseJitteringOff()
    volumes = []
    for port, entry in enumerate(entries):
        mapper.SetInputDataObject(port, _image_data(arrays[f"data_{port}"], entry["spacing"]))
        volume = vtkVolume()
        volume.SetProperty(_volume_property(arrays[f"tf_{port}"], entry["unit_distance"], entry["phong"]))
        volume.SetUserMatrix(_user_matrix(entry["world_from_image"]))
        volumes.append(volume)
    if len(volumes) == 1:
        volumes[0].SetMapper(mapper)
        return mapper, volumes[0]
    multi = vtkMultiVolume()
    multi.SetMapper(mapper)
    for port, volume in enumerate(volumes):
        multi.SetVolume(volume, port)
    return mapper, multi


def _mesh_actor(vertices, faces, normals, entry):
    """A translucent, Phong-lit polygon actor of a glvol boundary mesh (object frame + user matrix)."""
    from vtkmodules.util.numpy_support import numpy_to_vtk, numpy_to_vtkIdTypeArray
    from vtkmodules.vtkCommonCore import vtkPoints
    from vtkmodules.vtkCommonDataModel import vtkCellArray, vtkPolyData
    from vtkmodules.vtkRenderingCore import vtkActor, vtkPolyDataMapper

    points = vtkPoints()
    points.SetData(numpy_to_vtk(np.ascontiguousarray(vertices, np.float64), deep=True))
    offsets = np.arange(0, 3 * len(faces) + 1, 3, dtype=np.int64)
    triangles = vtkCellArray()
    triangles.SetData(numpy_to_vtkIdTypeArray(offsets, deep=True),
                      numpy_to_vtkIdTypeArray(np.ascontiguousarray(faces, np.int64).ravel(), deep=True))
    poly = vtkPolyData()
    poly.SetPoints(points)
    poly.SetPolys(triangles)
    vtk_normals = numpy_to_vtk(np.ascontiguousarray(normals, np.float64), deep=True)
    vtk_normals.SetName("Normals")
    poly.GetPointData().SetNormals(vtk_normals)  # glvol's area-weighted vertex normals
    mapper = vtkPolyDataMapper()
    mapper.SetInputData(poly)
    mapper.ScalarVisibilityOff()
    actor = vtkActor()
    actor.SetMapper(mapper)
    actor.SetUserMatrix(_user_matrix(entry["world_from_object"]))
    prop = actor.GetProperty()
    prop.SetColor(*entry["color"])
    prop.SetOpacity(entry["opacity"])
    prop.SetInterpolationToPhong()
    prop.SetAmbient(entry["phong"]["ambient"])
    prop.SetDiffuse(entry["phong"]["diffuse"])
    prop.SetSpecular(entry["phong"]["specular"])
    prop.SetSpecularColor(1.0, 1.0, 1.0)
    prop.SetSpecularPower(entry["phong"]["specular_power"])
    prop.BackfaceCullingOff()  # glvol draws a surface where a ray enters and where it leaves
    return mapper, actor


class _DrawCounter:
    """Counts each polygon mapper's draws (StartEvent) in a frame: 1 + peels (+ 1 when capped)."""

    def __init__(self, mappers):
        self.counts = [0] * len(mappers)
        for index, mapper in enumerate(mappers):
            mapper.AddObserver("StartEvent", lambda obj, event, index=index: self._count(index))

    def _count(self, index):
        self.counts[index] += 1

    def reset(self):
        self.counts = [0] * len(self.counts)

    def peels(self, cap: int):
        """(peels, cap reached) of the frame since the last reset; (0, False) without meshes."""
        passes = max(self.counts, default=0)
        if passes == 0:
            return 0, False
        return min(passes - 1, cap), passes - 1 > cap


def _render(folder: Path) -> None:
    """Build VTK's pipeline from ``folder``'s request once, render the camera path, write the result."""
    request = json.loads((folder / "request.json").read_text())
    with np.load(folder / "arrays.npz") as stored:
        arrays = {key: stored[key] for key in stored.files}
    import vtkmodules.vtkRenderingOpenGL2  # noqa: F401  (object factory: vtkRenderWindow -> EGL window)
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkCommonCore import vtkFloatArray, vtkVersion
    from vtkmodules.vtkRenderingCore import vtkLight, vtkRenderer, vtkRenderWindow

    log = _ErrorLog()
    cameras = request["cameras"]
    width, height = cameras[0]["width"], cameras[0]["height"]
    renderer = vtkRenderer()
    mapper = prop = None
    if request["volumes"]:
        mapper, prop = _volume_prop(arrays, request["volumes"], request["sample_distance"], request["mode"], log)
        renderer.AddVolume(prop)
    mesh_mappers = []
    for index, entry in enumerate(request["meshes"]):
        mesh_mapper, actor = _mesh_actor(arrays[f"mesh_vertices_{index}"], arrays[f"mesh_faces_{index}"],
                                         arrays[f"mesh_normals_{index}"], entry)
        log.watch(mesh_mapper)
        mesh_mappers.append(mesh_mapper)
        renderer.AddActor(actor)
    draws = _DrawCounter(mesh_mappers)
    peeling = bool(mesh_mappers)
    if peeling:
        renderer.SetUseDepthPeeling(1)
        renderer.SetUseDepthPeelingForVolumes(1)
        renderer.SetMaximumNumberOfPeels(request["max_peels"])
        renderer.SetOcclusionRatio(0.0)  # peel until no fragment is left
    renderer.SetBackground(0.0, 0.0, 0.0)
    renderer.SetBackgroundAlpha(0.0)  # transparent black: the framebuffer holds premultiplied RGBA
    renderer.AutomaticLightCreationOff()
    renderer.TwoSidedLightingOn()
    light = vtkLight()
    light.SetLightTypeToHeadlight()
    light.SetColor(1.0, 1.0, 1.0)
    light.SetIntensity(1.0)
    renderer.AddLight(light)

    window = log.watch(vtkRenderWindow())
    if window.GetClassName() != VTK_EGL_WINDOW:
        raise RuntimeError(f"VTK made a {window.GetClassName()}, not a {VTK_EGL_WINDOW}: VTK "
                           f"{vtkVersion.GetVTKVersion()} did not honour {VTK_WINDOW_VARIABLE}={VTK_EGL_WINDOW}")
    window.SetOffScreenRendering(1)
    window.SetMultiSamples(0)  # one sample at the pixel centre, as glvol's rays (VTK 9.7 defaults to MSAA)
    window.SetAlphaBitPlanes(1)  # destination alpha: the image's alpha, and dual depth peeling
    window.SetSize(width, height)
    window.AddRenderer(renderer)

    def frame(camera) -> float:
        _set_camera(renderer.GetActiveCamera(), camera)
        renderer.ResetCameraClippingRange()
        draws.reset()
        t0 = time.perf_counter()
        window.Render()
        window.WaitForCompletion()  # glFinish
        return (time.perf_counter() - t0) * 1e3

    frame(cameras[0])  # warm-up: context, shader compile, texture upload
    log.check("the warm-up frame")
    if mapper is not None and not mapper.IsRenderSupported(window, prop.GetProperty()):
        raise RuntimeError("vtkOpenGLGPUVolumeRayCastMapper reports that this GL context cannot render volumes")
    times_ms, peels, capped, image, readback_ms = [], [], False, None, None
    for _ in range(request["repeats"]):
        for camera in cameras:
            times_ms.append(frame(camera))
            frame_peels, frame_capped = draws.peels(request["max_peels"])
            peels.append(frame_peels)
            capped |= frame_capped
            if image is None:
                t0 = time.perf_counter()
                pixels = vtkFloatArray()
                window.GetRGBAPixelData(0, 0, width - 1, height - 1, 0, pixels)
                readback_ms = (time.perf_counter() - t0) * 1e3
                image = vtk_to_numpy(pixels).reshape(height, width, 4)[::-1]  # GL rows run bottom up
    log.check("the timed frames")
    np.save(folder / "image.npy", np.ascontiguousarray(image, dtype=np.float32))
    shaded = [entry["phong"] is not None for entry in request["volumes"]]
    info = {
        "vtk": vtkVersion.GetVTKVersion(),
        **_gl_strings(window),
        "window": window.GetClassName(),
        "mapper": None if mapper is None else mapper.GetClassName(),
        "mapper_input_ports": None if mapper is None else mapper.GetNumberOfInputPorts(),
        "volume_prop": None if prop is None else prop.GetClassName(),
        "volumes": len(request["volumes"]),
        "meshes": len(request["meshes"]),
        "mode": request["mode"],
        "sample_distance_mm": request["sample_distance"],
        "image_size": [width, height],
        "cameras": len(cameras),
        "repeats": request["repeats"],
        "shaded": any(shaded),
        "specular_power": next((e["phong"]["specular_power"] for e in request["volumes"] if e["phong"]), None),
        "depth_peeling": peeling,
        "max_peels": request["max_peels"] if peeling else None,
        "occlusion_ratio": renderer.GetOcclusionRatio() if peeling else None,
        "used_depth_peeling": bool(renderer.GetLastRenderingUsedDepthPeeling()),
        "depth_peels": peels,
        "peel_cap_reached": capped,
        "ignored": request["ignored"],
        "timing": "Render() + WaitForCompletion() (glFinish) per frame, after 1 warm-up frame; "
                  "one frame per camera and repeat",
        "readback_ms": readback_ms,
    }
    (folder / "result.json").write_text(json.dumps({"times_ms": times_ms, "info": info}))


def main(argv=None) -> int:
    """Worker entry point: ``python -m glvol.bench.vtk_peer.worker DIR``."""
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        print("usage: python -m glvol.bench.vtk_peer.worker DIR (holding request.json and arrays.npz)", file=sys.stderr)
        return 2
    _render(Path(argv[0]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
