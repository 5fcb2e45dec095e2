"""VTK's GPU ray cast mapper as a peer of glvol's renderer (``glvol bench device``, ``multivolume``).

The peer renders the scene glvol renders — the same volumes and placements, transfer
functions, translucent meshes, camera path and sample distance — with
``vtkOpenGLGPUVolumeRayCastMapper`` (one volume: a vtkVolume; 2..10 volumes: one mapper
with an input per port, registered in a ``vtkMultiVolume``) and polygon actors, on the
same driver (Mesa through an offscreen EGL window; no X display is needed), and times it.
Scenes VTK cannot render raise :class:`PeerUnsupported`, whose message is the reason
(the benchmarks print "n.p.: <reason>").

VTK runs in its own process (``python -m glvol.bench.vtk_peer.worker DIR``) so that its GL
context never shares a process with glvol's moderngl context. The request goes to the
worker as ``DIR/request.json`` and ``DIR/arrays.npz``; the worker writes
``DIR/result.json`` and ``DIR/image.npy``. The worker selects EGL with the environment
variable ``VTK_DEFAULT_OPENGL_WINDOW=vtkEGLRenderWindow`` (honoured by VTK >= 9.4).

Three programs, one module each: :mod:`.request` turns glvol's scene objects into the
worker's plain arrays and JSON (no VTK), :mod:`.runner` writes them, runs the worker and
reads its result, :mod:`.worker` is the worker process (the only one that imports VTK).

How glvol's set-up maps onto VTK
--------------------------------
============================  ==========================================================
glvol                         VTK
============================  ==========================================================
Volume box [-0.5, n - 0.5]    vtkImageData with the voxels as *cell* data (n + 1 points
(whole voxels, clamped        a side, origin -spacing / 2): VTK's texture then spans the
trilinear filtering)          same box and clamps at its edge, as glvol's atlas does
world_from_voxel              spacing on the image, the rotation and translation as the
                              vtkVolume's user matrix (rigid, so VTK's sample distance
                              stays in world mm); a reflection is turned into a rotation
                              by reversing the data along i; shear is refused
TF [value, r, g, b, alpha]    vtkColorTransferFunction (RGB space) and
                              vtkPiecewiseFunction with the same points, clamped outside
alpha per unit_distance mm    SetScalarOpacityUnitDistance(unit_distance): VTK corrects
                              alpha_d = 1 - (1 - alpha)^(d / unit), glvol's
                              1 - exp(-sigma d) with sigma = -ln(1 - alpha) / unit
sample distance (mm)          SetSampleDistance, AutoAdjustSampleDistances off,
                              ImageSampleDistance 1, no jittering
Camera eye/target/up/fov_y    vtkCamera position/focal point/view up/view angle (vertical);
orthographic ortho_height     parallel projection with parallel scale ortho_height / 2
Phong(k_a, k_d, k_s, p)       ambient k_a, diffuse k_d, specular k_s, specular power p / 4
of a volume leaf (its         (volumes; see below); a leaf without ``shading`` is unshaded
``shading``)                  unless ``shaded=True`` (then glvol's default Phong)
headlight                     vtkLight headlight (white, intensity 1), two-sided lighting;
                              the scene's own lights are not translated (headlight only)
several volume leaves         one mapper, input port i = volume i, each a vtkVolume with its
(thesis 3.2.3, blending)      own property and user matrix, all set in one vtkMultiVolume;
                              VTK composites the volumes' samples one after the other at
                              each step, glvol adds their extinctions (close at small steps)
at most 10 volumes            vtkGPUVolumeRayCastMapper has 10 input ports (its constructor
                              calls SetNumberOfInputPorts(10)): more -> PeerUnsupported
mode "mip"                    SetBlendModeToMaximumIntensity, one volume only (VTK's
                              multi-volume path composites only) -> else PeerUnsupported;
                              meshes are not drawn in MIP (nor are glvol's surfaces)
leaf surface (boundary Mesh,  vtkPolyData actor: the mesh's vertices, triangles and glvol's
world_from_object, Surface    area-weighted vertex normals, world_from_object as the actor's
colour, opacity, Phong)       user matrix, colour = Surface colour, opacity = Surface
                              opacity, ambient / diffuse / specular k_a, k_d, k_s and
                              specular power p (VTK's polygon headlight lobe is
                              max(n.z, 0)^p = glvol's (n.h)^p for h = v); drawn for material
                              leaves and for volume leaves with a visible surface
material interior extinction  no VTK equivalent (a polygon actor has no interior): ignored,
                              listed in info["ignored"]; a material leaf without a visible
                              surface draws nothing
translucency order            dual depth peeling: SetUseDepthPeeling(1),
                              SetUseDepthPeelingForVolumes(1), MaximumNumberOfPeels
                              ``MAX_PEELS`` (large: 0 would mean zero peels), occlusion ratio
                              0 (peel until no fragment is left); on only with meshes
CSG nodes                     no VTK equivalent -> PeerUnsupported
a volume leaf's boundary      VTK clips a volume only to its box: another boundary ->
other than its box            PeerUnsupported
============================  ==========================================================

Known differences (they are different integrators): VTK places its first sample one step
inside the box and steps until it leaves it, glvol samples the midpoints of equal
sub-intervals of each segment; VTK stops a ray once its opacity passes 1 - 1/255, and
``glvol bench device`` runs glvol without early termination; VTK's headlight sits at the
eye (its direction varies per pixel in perspective), glvol's shines along the view
direction; VTK reflects the light (Phong, r.v) where glvol uses the half vector
(Blinn-Phong, n.h). For a headlight h = v, so glvol's lobe is cos(theta)^p and VTK's
cos(2 theta)^p'; their curvatures at theta = 0 agree for p' = p / 4, the specular power
used here. For surfaces VTK's polygon shader lights a headlight with the view axis as the
eye direction (lobe max(n.z, 0)^p), glvol's half vector uses each pixel's eye direction, so
highlights away from the image centre differ. VTK composites overlapping volumes sample
after sample, glvol adds their extinctions. VTK clamps shaded colours to [0, 1]; glvol does
not. VTK's image is 8 bits per channel (glvol's is float32).
"""
from .request import (MAX_PEELS, MAX_VTK_INPUTS, ORTHONORMAL_TOLERANCE, SPECULAR_POWER_FROM_SHININESS,
                      PeerUnsupported, build_request, scene_parts, tf_points_in_data_units, vtk_image_placement)
from .runner import (STDERR_TAIL, VTK_EGL_WINDOW, VTK_MIN_VERSION, VTK_WINDOW_VARIABLE, WORKER_TIMEOUT_S, VtkResult,
                     render_vtk, render_vtk_scene, run_worker, vtk_available, vtk_version)

__all__ = [
    "MAX_PEELS", "MAX_VTK_INPUTS", "ORTHONORMAL_TOLERANCE", "SPECULAR_POWER_FROM_SHININESS", "PeerUnsupported",
    "build_request", "scene_parts", "tf_points_in_data_units", "vtk_image_placement", "STDERR_TAIL", "VTK_EGL_WINDOW",
    "VTK_MIN_VERSION", "VTK_WINDOW_VARIABLE", "WORKER_TIMEOUT_S", "VtkResult", "render_vtk", "render_vtk_scene",
    "run_worker", "vtk_available", "vtk_version",
]
