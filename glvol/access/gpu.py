"""Path safety on the GPU: Algorithm 4 (thesis 6.3) as ``glsl/access/path_safety.comp``, in chunks.

The kernel is the brute force of the thesis: one invocation per output voxel x₁ (8 × 8 × 8 work
groups), voxels outside the ROI sphere skipped, and for every target surface element a ray through
the blocking value (Eq. 6.2–6.15; the discretization of glvol.access.reference, sample for sample).
Each value kind is a specialization define (``ACCESS_SVV``, ``ACCESS_ISBV``, ``ACCESS_IVBV``,
``ACCESS_BVV``): a run compiles only the kinds it asks for.

What the kernel reads of an :class:`~glvol.access.AccessCase`:

=====================  =========================================================================
``blocking.b``         R32F 3D texture, ``GL_LINEAR``, ``GL_CLAMP_TO_BORDER`` border 0
                       (unit ``UNIT_ACCESS_BLOCKING``), with ``voxel_from_world``
``target.occupancy``   the same (unit ``UNIT_ACCESS_OCCUPANCY``), I_T = [o >= ``target.level``]
``target.surface``     SSBO of ``SurfaceElement`` (``BINDING_ACCESS_ELEMENTS``, glvol.gl.layout)
``grid``               shape, ``world_from_voxel``, the ROI sphere
scalars                ``step_mm``, ``svv_epsilon``, ``clear_target``; the self-occlusion allowance
                       of glvol.access.reference (:data:`~glvol.access.reference.SELF_SKIP`)
=====================  =========================================================================

and it writes one ``AccessSums`` record per output voxel (``BINDING_ACCESS_SUMS``), added to across
the chunks of target elements; the host reads each slab's sums back when its last chunk is done and
finishes the values in float64 (:func:`glvol.access.reference.finish`).

**Chunks** (glvol.access.chunks): output slabs (i-layers) times ranges of surface elements, each
sized from the measured cost per ray sample to take about ``chunk_seconds`` (0.25 s). Between
chunks a progress bar advances and Ctrl-C (KeyboardInterrupt) is answered: the dispatch in flight
finishes, the GL objects are released, the exception goes on to the caller (the command line then
writes nothing).

On Mesa's llvmpipe, which ends an invocation's loops after 65,535 iterations in all, the chunks also
cap the elements per dispatch (glvol.access.chunks, "Loop limit").

**Empty-space skipping** (``skip_empty=True``; the fast method, glvol.access.fast): the rays jump over
samples that read b = 0 or o = 0 for certain (free-radius textures of glvol.access.empty,
glsl/access/skip.glsl), which leaves every sum as it is to the bit; off by default, so that
:func:`path_safety` is Algorithm 4 as the thesis writes it, the baseline the fast method is measured
against. Both modes (grid, voxel list) run through one chunk loop (``PathSafetyKernel._accumulate``).

**Accuracy against the float64 reference** (tests/test_access_gpu.py): the same samples in float32
with the driver's trilinear filtering; measured on llvmpipe, every kind within 1.1e-6 of its largest
value. Where they can differ more: a ray whose B lies within round-off of ε may fall on the other side
of it (SVV), a sample on the target's iso-surface may read I_T differently (T, and an element's part
at a grazing angle), a ray length on an integer multiple of γ may get one step more or less, and a
GPU's 8-bit filtering weights err by up to 2⁻⁹ of a texel difference per sample.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .. import validation
from ..errors import DeviceLimitError
from ..gl import layout
from ..gl.context import SOFTWARE_RENDERERS
from ..gl.uniforms import mat4_uniform, set_uniforms
from . import empty
from .case import AccessCase
from .chunks import CHUNK_SECONDS, SOFTWARE_LOOP_LIMIT, Chunk, ChunkSchedule, element_caps, ray_iterations, unit_samples
from .grid import OutputGrid
from .kinds import kinds_of
from .reference import BOX_SLACK, SELF_SKIP, finish
from .result import PathSafety

KERNEL = "access/path_safety.comp"

#: The kernel's ROI test admits voxel centres this fraction of a voxel beyond the sphere (float32
#: round-off of |x − c|); the host then keeps exactly the voxels of OutputGrid.in_roi (float64).
GPU_ROI_SLACK = 1e-3

#: Largest sums buffer (bytes) a chunk writes, below the device's GL_MAX_SHADER_STORAGE_BLOCK_SIZE.
MAX_SUMS_BYTES = 64 << 20

#: The kind -> specialization define.
KIND_DEFINES = {"svv": "ACCESS_SVV", "isbv": "ACCESS_ISBV", "ivbv": "ACCESS_IVBV", "bvv": "ACCESS_BVV"}

#: The sums each kind is finished from (AccessSums fields, glvol.gl.layout.ACCESS_SUMS).
SUMS_OF_KIND = {"svv": ("front_area", "clear_area"), "isbv": ("isbv",), "ivbv": ("ivbv",), "bvv": ("bvv",)}


def _ceil_div(a: int, b: int) -> int:
    return -(-int(a) // int(b))


def specialization(kinds, voxel_list: bool = False, skip_empty: bool = False) -> dict:
    """The defines of a program computing ``kinds`` (names), in grid or voxel-list mode, with or without
    empty-space skipping (glsl/access/skip.glsl)."""
    names = [k.name for k in kinds_of(kinds)]
    defines = {KIND_DEFINES[name]: 1 for name in names}
    if voxel_list:
        defines["ACCESS_VOXEL_LIST"] = 1
    if skip_empty:
        defines["ACCESS_SKIP_EMPTY"] = 1
    return defines


@dataclass
class RunStats:
    """What a GPU run did: chunks dispatched, their time, the measured rate.

    Attributes
    ----------
    chunks : int
    seconds : float
        Time in dispatches (each finished before the next: the chunks' sum).
    samples : float
        Estimated ray samples (glvol.access.chunks' cost model).
    seconds_per_sample : float
        The last estimate of the device's rate.
    """

    chunks: int = 0
    seconds: float = 0.0
    samples: float = 0.0
    seconds_per_sample: float = float("nan")

    def add(self, schedule: ChunkSchedule) -> None:
        self.chunks += schedule.chunks
        self.seconds += schedule.elapsed_s
        self.samples += schedule.samples_done
        self.seconds_per_sample = schedule.seconds_per_sample


class _Progress:
    """A tqdm bar over estimated ray samples, or nothing (``enabled`` False, or tqdm missing)."""

    def __init__(self, total: float, enabled, description: str):
        self.bar = None
        if enabled is False or total <= 0:
            return
        try:
            from tqdm import tqdm
        except ImportError:  # the bar is a convenience; the computation does not need it
            return
        self.bar = tqdm(total=total, unit=" samples", unit_scale=True, desc=description, leave=False,
                        disable=None if enabled is None else not enabled)

    def update(self, samples: float) -> None:
        if self.bar is not None:
            self.bar.update(samples)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


class PathSafetyKernel:
    """The GPU resources of one :class:`AccessCase`: its two textures, its element buffer, programs.

    Parameters
    ----------
    case : AccessCase
    glctx : glvol.gl.context.GLContext, optional
        Default :func:`glvol.gl.context.shared_context`.
    elements : glvol.access.target.SurfaceElements, optional
        The surface elements the rays start from (default the target's own; the fast method passes
        clustered ones, glvol.access.fast).

    ==================  ==================================================================
    method              what
    ==================  ==================================================================
    ``grid_sums``       the sums of every ROI voxel of a grid (Algorithm 4, 8³ work groups)
    ``list_sums``       the sums of listed voxels of a grid (the refinement's and the exact pass's)
    ``free_textures``   the free-radius textures of empty-space skipping (made on first use)
    ``source``          the final GLSL of one specialization
    ``release``         free the GL objects (also on KeyboardInterrupt, via ``with``)
    ==================  ==================================================================

    Raises
    ------
    glvol.errors.DeviceLimitError
        A field exceeds GL_MAX_3D_TEXTURE_SIZE.
    """

    def __init__(self, case: AccessCase, glctx=None, elements=None):
        validation.instance(case, "case", AccessCase, "build one with glvol.access.prepare")
        if glctx is None:
            from ..gl.context import shared_context

            glctx = shared_context()
        self.case = case
        self.glctx = glctx
        self.surface = case.target.surface if elements is None else elements
        self._objects = []
        self._free = None
        #: Shares of voxels of b and of o with a positive free radius, once the skipping textures exist.
        self.free_shares = None
        glctx.make_current()
        limit = glctx.max_3d_texture_size
        for name, data in (("blocking field", case.blocking.b), ("target occupancy", case.target.occupancy)):
            if max(data.shape) > limit:
                raise DeviceLimitError(f"path safety: the {name} of shape {data.shape} exceeds GL_MAX_3D_TEXTURE_SIZE "
                                       f"= {limit}; lower the ROI radius or raise the blockers' spacing")
        try:
            self.blocking = self._texture(case.blocking.b)
            self.occupancy = self._texture(case.target.occupancy)
            self.sampler = self._keep(glctx.ctx.sampler(filter=self._linear(), border_color=(0.0, 0.0, 0.0, 0.0)))
            packed = self.surface.packed()
            self.elements = self._keep(glctx.ctx.buffer(np.ascontiguousarray(packed).view(layout.SURFACE_ELEMENT).tobytes()))
            self.element_count = len(packed)
            self.sums_capacity = max(1, min(MAX_SUMS_BYTES, glctx.max_ssbo_size) // layout.ACCESS_SUMS.itemsize)
            self.sums = self._keep(glctx.ctx.buffer(reserve=self.sums_capacity * layout.ACCESS_SUMS.itemsize))
            renderer = str(glctx.ctx.info.get("GL_RENDERER", "")).lower()
            #: Loop iterations an invocation may take, where the driver ends loops (llvmpipe), else None.
            self.loop_limit = SOFTWARE_LOOP_LIMIT if any(name in renderer for name in SOFTWARE_RENDERERS) else None
        except BaseException:
            self.release()
            raise

    @staticmethod
    def _linear():
        import moderngl

        return moderngl.LINEAR, moderngl.LINEAR

    def _keep(self, obj):
        self._objects.append(obj)
        return obj

    def _texture(self, data: np.ndarray):
        """An R32F 3D texture, texel (i, j, k) = data[i, j, k]."""
        texels = np.ascontiguousarray(np.asarray(data, dtype=np.float32).transpose(2, 1, 0))  # (nz, ny, nx)
        nz, ny, nx = texels.shape
        return self._keep(self.glctx.ctx.texture3d((nx, ny, nz), 1, texels.tobytes(), dtype="f4"))

    def release(self) -> None:
        """Free the textures, buffers and sampler."""
        for obj in self._objects:
            obj.release()
        self._objects = []
        self._free = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()
        return False

    # ---- programs --------------------------------------------------------------------------

    def source(self, kinds=None, voxel_list: bool = False, skip_empty: bool = False) -> str:
        """The final GLSL of the kernel computing ``kinds`` (default all four)."""
        return self.glctx.programs.compute(KERNEL, specialization(kinds, voxel_list, skip_empty))[1].text

    def free_textures(self):
        """The free-radius textures of b and o (glvol.access.empty), made on first use."""
        if self._free is None:
            case = self.case
            fields = ((case.blocking.b, case.blocking.world_from_voxel),
                      (case.target.occupancy, case.target.world_from_voxel))
            radii = [empty.free_radius(data, m) for data, m in fields]
            self._free = tuple(self._texture(r) for r in radii)
            self.free_shares = tuple(empty.empty_share(r) for r in radii)
        return self._free

    def _program(self, kinds, voxel_list: bool, skip_empty: bool = False):
        program = self.glctx.programs.compute(KERNEL, specialization(kinds, voxel_list, skip_empty))[0]
        case = self.case
        if skip_empty:
            set_uniforms(program, {
                "blocking_free_voxel_mm": empty.axis_bound_mm(case.blocking.world_from_voxel),
                "occupancy_free_voxel_mm": empty.axis_bound_mm(case.target.world_from_voxel),
            })
        lo, hi = case.target.inner_box_voxel()
        set_uniforms(program, {
            "blockingVoxelFromWorld": mat4_uniform(case.blocking.voxel_from_world),
            "targetVoxelFromWorld": mat4_uniform(case.target.voxel_from_world),
            "target_level": float(case.target.level),
            "step_mm": float(case.step_mm),
            "svv_epsilon": float(case.svv_epsilon),
            "self_skip_mm": float(SELF_SKIP * np.max(case.target.spacing)),
            "clear_target": bool(case.clear_target),
            "target_box_lo": tuple(float(v) for v in lo - BOX_SLACK),
            "target_box_hi": tuple(float(v) for v in hi + BOX_SLACK),
        })
        return program

    def _bind(self, skip_empty: bool = False) -> None:
        if skip_empty:
            blocking_free, occupancy_free = self.free_textures()
            blocking_free.use(location=layout.UNITS["UNIT_ACCESS_BLOCKING_FREE"])
            occupancy_free.use(location=layout.UNITS["UNIT_ACCESS_OCCUPANCY_FREE"])
        self.blocking.use(location=layout.UNITS["UNIT_ACCESS_BLOCKING"])
        self.occupancy.use(location=layout.UNITS["UNIT_ACCESS_OCCUPANCY"])
        self.sampler.use(location=layout.UNITS["UNIT_ACCESS_BLOCKING"])
        self.sampler.use(location=layout.UNITS["UNIT_ACCESS_OCCUPANCY"])
        self.elements.bind_to_storage_buffer(layout.BINDINGS["BINDING_ACCESS_ELEMENTS"])
        self.sums.bind_to_storage_buffer(layout.BINDINGS["BINDING_ACCESS_SUMS"])

    def _grid_uniforms(self, program, grid: OutputGrid) -> None:
        set_uniforms(program, {
            "output_shape": tuple(int(n) for n in grid.shape),
            "worldFromOutputVoxel": mat4_uniform(grid.world_from_voxel),
            "roi_centre_world": tuple(float(v) for v in grid.centre_world),
            "roi_radius_mm": float(grid.radius_mm + GPU_ROI_SLACK * float(np.min(grid.spacing))),
        })

    def _run(self, program, chunk: Chunk, uniforms: dict, groups: tuple) -> float:
        """Dispatch one chunk and wait for it; returns its duration, s."""
        set_uniforms(program, {"element_begin": chunk.element_begin, "element_end": chunk.element_end, **uniforms})
        start = time.perf_counter()
        program.run(*groups)
        self.glctx.ctx.memory_barrier()
        self.glctx.ctx.finish()
        return time.perf_counter() - start

    def _read_sums(self, count: int) -> np.ndarray:
        return np.frombuffer(self.sums.read(size=count * layout.ACCESS_SUMS.itemsize), dtype=layout.ACCESS_SUMS)

    def _schedule(self, grid: OutputGrid, flat_voxels: np.ndarray, units: np.ndarray, unit_count: int, kinds,
                  chunk_seconds: float, max_units: int, seconds_per_sample) -> ChunkSchedule:
        case = self.case
        names = {k.name for k in kinds_of(kinds)}
        both = bool(names & {"svv", "isbv"}) and bool(names & {"ivbv", "bvv"})
        x = _voxel_centres(grid, flat_voxels)
        distance = np.linalg.norm(x - case.target.centroid_world, axis=1)
        weights = unit_samples(distance, units, unit_count, case.step_mm, case.target.radius_mm(), both)
        caps = None
        if self.loop_limit is not None and len(x):
            from scipy.spatial import cKDTree

            nearest = cKDTree(self.surface.points_world).query(x)[0]
            longest = np.zeros(unit_count)
            np.maximum.at(longest, units, distance + case.target.radius_mm())
            shortest = np.full(unit_count, np.inf)
            np.minimum.at(shortest, units, nearest)
            lo, hi = case.target.box_world()
            iterations = ray_iterations(longest, shortest, case.step_mm, float(np.linalg.norm(hi - lo)))
            caps = element_caps(iterations, self.loop_limit)
            if np.any((caps < 1) & (weights > 0)):
                raise DeviceLimitError(f"path safety: one ray takes up to {int(iterations.max())} loop iterations, above "
                                       f"the {self.loop_limit} this driver allows an invocation; raise step_mm")
        return ChunkSchedule(weights, self.element_count, chunk_seconds, max_units, seconds_per_sample, caps)

    # ---- the two modes ---------------------------------------------------------------------

    def _accumulate(self, program, schedule: ChunkSchedule, layout_of, store, progress, description: str,
                    on_chunk, stats) -> None:
        """The one chunk loop of both modes (Algorithm 4 cut into dispatches, glvol.access.chunks).

        For every chunk of ``schedule``: ``layout_of(chunk)`` gives (slots, uniforms, work groups); its
        sums (``slots`` records) are cleared before its first element range, the dispatch runs and is
        timed, and after its last range ``store(chunk, sums)`` takes them. Between chunks the bar
        advances, ``on_chunk`` is called and a KeyboardInterrupt goes on (the dispatch in flight has
        finished); ``stats`` gets what ran either way.
        """
        bar = _Progress(schedule.total_samples, progress, description)
        try:
            for chunk in schedule:
                slots, uniforms, groups = layout_of(chunk)
                if chunk.element_begin == 0:
                    self.sums.clear(size=slots * layout.ACCESS_SUMS.itemsize)
                schedule.measured(chunk, self._run(program, chunk, uniforms, groups))
                if chunk.last_of_units:
                    store(chunk, self._read_sums(slots))
                bar.update(chunk.samples)
                if on_chunk is not None:
                    on_chunk(chunk)
        finally:
            bar.close()
            if stats is not None:
                stats.add(schedule)

    def grid_sums(self, grid: OutputGrid, kinds=None, *, chunk_seconds: float = CHUNK_SECONDS, progress=None,
                  on_chunk=None, seconds_per_sample: float = None, stats: RunStats = None,
                  skip_empty: bool = False) -> dict:
        """Algorithm 4 over every ROI voxel of ``grid``: the sums, float64, per AccessSums field.

        Parameters
        ----------
        grid : OutputGrid
        kinds : str or sequence of str, optional
            Default all four.
        chunk_seconds : float, default 0.25
            Target duration of one dispatch.
        progress : bool, optional
            Show a progress bar (default: when stderr is a terminal).
        on_chunk : callable(Chunk), optional
            Called after each chunk (tests interrupt through it).
        seconds_per_sample : float, optional
            The device's rate, when known (default: measured).
        stats : RunStats, optional
            Filled with what the run did.
        skip_empty : bool, default False
            Jump over samples that read 0 (glsl/access/skip.glsl): the same sums, fewer loop iterations.
            False is Algorithm 4 as the thesis writes it.

        Returns
        -------
        dict str -> (nx, ny, nz) float64
            Zero outside the ROI.
        """
        validation.instance(grid, "grid", OutputGrid, "build one with glvol.access.output_grid")
        self.glctx.make_current()
        program = self._program(kinds, voxel_list=False, skip_empty=skip_empty)
        self._grid_uniforms(program, grid)
        self._bind(skip_empty)
        nx, ny, nz = grid.shape
        plane = ny * nz
        roi = np.flatnonzero(_gpu_roi(grid).reshape(-1))
        schedule = self._schedule(grid, roi, roi // plane, nx, kinds, chunk_seconds,
                                  max(1, self.sums_capacity // plane), seconds_per_sample)
        if self.sums_capacity < plane:
            raise DeviceLimitError(f"path safety: one output layer of {ny} x {nz} voxels exceeds the sums buffer "
                                   f"({self.sums_capacity} voxels); raise the output spacing")
        out = {name: np.zeros(grid.shape) for name in layout.ACCESS_SUMS.names}
        group = layout.WORK_GROUPS["ACCESS_GROUP_SIZE"]

        def layout_of(chunk):  # a slab of i-layers; i runs along the invocations' z
            i0, i1 = chunk.unit_begin, chunk.unit_end
            g0 = i0 // group
            uniforms = {"group_offset": (0, 0, g0), "slab_first_i": i0, "slab_end_i": i1}
            groups = (_ceil_div(nz, group), _ceil_div(ny, group), _ceil_div(i1 - g0 * group, group))
            return (i1 - i0) * plane, uniforms, groups

        def store(chunk, sums):
            i0, i1 = chunk.unit_begin, chunk.unit_end
            sums = sums.reshape(i1 - i0, ny, nz)
            for name in out:
                out[name][i0:i1] = sums[name]

        self._accumulate(program, schedule, layout_of, store, progress, "path safety", on_chunk, stats)
        return out

    def list_sums(self, grid: OutputGrid, voxels, kinds=None, *, chunk_seconds: float = CHUNK_SECONDS,
                  progress=None, on_chunk=None, seconds_per_sample: float = None, stats: RunStats = None,
                  skip_empty: bool = False) -> dict:
        """The sums of listed voxels of ``grid`` (C-order flat indices, in the ROI), float64, (len(voxels),)
        per AccessSums field; the same kernel in voxel-list mode (parameters as :meth:`grid_sums`)."""
        validation.instance(grid, "grid", OutputGrid, "build one with glvol.access.output_grid")
        voxels = np.asarray(voxels, dtype=np.int64).reshape(-1)
        out = {name: np.zeros(len(voxels)) for name in layout.ACCESS_SUMS.names}
        if len(voxels) == 0:
            return out
        self.glctx.make_current()
        program = self._program(kinds, voxel_list=True, skip_empty=skip_empty)
        set_uniforms(program, {"output_shape": tuple(int(n) for n in grid.shape),
                               "worldFromOutputVoxel": mat4_uniform(grid.world_from_voxel)})
        listed = self.glctx.ctx.buffer(voxels.astype(np.uint32).tobytes())
        try:
            self._bind(skip_empty)
            listed.bind_to_storage_buffer(layout.BINDINGS["BINDING_ACCESS_VOXELS"])
            group = layout.WORK_GROUPS["ACCESS_LIST_GROUP_SIZE"]
            units = np.arange(len(voxels)) // group  # a unit: one work group's voxels
            unit_count = _ceil_div(len(voxels), group)
            schedule = self._schedule(grid, voxels, units, unit_count, kinds, chunk_seconds,
                                      max(1, self.sums_capacity // group), seconds_per_sample)

            def span(chunk):
                return chunk.unit_begin * group, min(chunk.unit_end * group, len(voxels))

            def layout_of(chunk):
                q0, q1 = span(chunk)
                return q1 - q0, {"list_begin": q0, "list_count": q1 - q0}, (_ceil_div(q1 - q0, group), 1, 1)

            def store(chunk, sums):
                q0, q1 = span(chunk)
                for name in out:
                    out[name][q0:q1] = sums[name]

            self._accumulate(program, schedule, layout_of, store, progress, "path safety (refinement)", on_chunk, stats)
        finally:
            listed.release()
        return out


def _voxel_centres(grid: OutputGrid, flat: np.ndarray) -> np.ndarray:
    """(v, 3) world centres of C-order flat voxel indices of ``grid``."""
    idx = np.stack(np.unravel_index(flat, grid.shape), axis=1).astype(np.float64)
    return idx @ grid.world_from_voxel[:3, :3].T + grid.world_from_voxel[:3, 3]


def _gpu_roi(grid: OutputGrid) -> np.ndarray:
    """The voxels the kernel computes: the ROI sphere with :data:`GPU_ROI_SLACK` (a superset of in_roi)."""
    d = np.linalg.norm(grid.points_world() - grid.centre_world, axis=1)
    return (d <= grid.radius_mm + GPU_ROI_SLACK * float(np.min(grid.spacing))).reshape(grid.shape)


def finished(sums: dict, kinds, roi: np.ndarray, grid: OutputGrid) -> dict:
    """PathSafety per kind from grid sums (FINALIZEVALUE in float64), NaN outside ``roi``."""
    out = {}
    values = finish({k: v[roi] for k, v in sums.items()}, [k.name for k in kinds_of(kinds)])
    for kind in kinds_of(kinds):
        full = np.full(grid.shape, np.nan)
        full[roi] = values[kind.name]
        out[kind.name] = PathSafety(kind, full, grid)
    return out


def path_safety(case: AccessCase, kinds=None, *, glctx=None, chunk_seconds: float = CHUNK_SECONDS, progress=None,
                on_chunk=None, stats: RunStats = None, skip_empty: bool = False) -> dict:
    """Every requested value kind on the case's output grid by the GPU brute force (Algorithm 4).

    The same results as :func:`glvol.access.reference.path_safety` (NaN outside the ROI sphere), to
    float32 and the driver's texture filtering (module docstring).

    Parameters
    ----------
    case : AccessCase
    kinds : str or sequence of str, optional
        ``"svv"``, ``"isbv"``, ``"ivbv"``, ``"bvv"`` (default all four); the program holds only these.
    glctx : GLContext, optional
    chunk_seconds : float, default 0.25
        Target duration of one dispatch (glvol.access.chunks).
    progress : bool, optional
        Progress bar on stderr (default: when it is a terminal).
    on_chunk : callable(Chunk), optional
        Called after every chunk.
    stats : RunStats, optional
        Filled with the chunks, their time and the measured rate.
    skip_empty : bool, default False
        Jump over the samples that read 0 (glsl/access/skip.glsl; the same values to the bit). False:
        Algorithm 4 as the thesis writes it, the baseline of the fast method.

    Returns
    -------
    dict str -> PathSafety

    Raises
    ------
    KeyboardInterrupt
        Passed on after the chunk in flight; the GL objects are released.
    """
    validation.instance(case, "case", AccessCase, "build one with glvol.access.prepare")
    wanted = kinds_of(kinds)
    with PathSafetyKernel(case, glctx) as kernel:
        sums = kernel.grid_sums(case.grid, [k.name for k in wanted], chunk_seconds=chunk_seconds, progress=progress,
                                on_chunk=on_chunk, stats=stats, skip_empty=skip_empty)
    return finished(sums, [k.name for k in wanted], case.grid.in_roi(), case.grid)
