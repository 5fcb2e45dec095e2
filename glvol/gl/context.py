"""Headless OpenGL 4.3 contexts: EGL by default, OSMesa as the second backend.

Choose with ``backend=`` or the ``GLVOL_BACKEND`` environment variable
(``egl`` | ``osmesa`` | ``auto``; auto tries EGL, then OSMesa).

EGL device selection (one worker per GPU on a multi-GPU node, docs/scale.md): ``device=N`` creates
the context on the N-th device of ``eglQueryDevicesEXT`` (:func:`egl_devices` lists them; glcontext's
``device_index``). The default is glcontext's: ``GLCONTEXT_DEVICE_INDEX`` when set, else device 0.
OSMesa has no devices: it accepts only device 0.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field

from ..errors import UnsupportedContextError
from .shader import ProgramCache

REQUIRED_GL = 430
BACKENDS = ("auto", "egl", "osmesa")

# GL enums moderngl has no flag for.
GL_DEPTH_CLAMP = 0x864F
GL_MAX_3D_TEXTURE_SIZE = 0x8073
GL_MAX_SHADER_STORAGE_BLOCK_SIZE = 0x90DE
#: GL_NVX_gpu_memory_info: dedicated video memory in KiB.
GL_GPU_MEMORY_INFO_DEDICATED_VIDMEM_NVX = 0x9047
#: GL_ATI_meminfo: free texture memory in KiB (the first of four integers).
GL_TEXTURE_FREE_MEMORY_ATI = 0x87FC
#: Renderer names of Mesa's software rasterizers: their "device memory" is the host's.
SOFTWARE_RENDERERS = ("llvmpipe", "softpipe", "swrast", "lavapipe")


@dataclass(eq=False)
class GLContext:
    """A moderngl context with glvol's program cache and the limits glvol relies on."""

    ctx: object
    backend: str
    #: The EGL device index it was created on (0 for OSMesa).
    device: int = 0
    programs: ProgramCache = field(init=False)

    def __post_init__(self):
        self.programs = ProgramCache(self.ctx)

    @property
    def info(self) -> dict:
        i = self.ctx.info
        info = {
            "backend": self.backend,
            "device": self.device,
            "vendor": i.get("GL_VENDOR"),
            "renderer": i.get("GL_RENDERER"),
            "version": i.get("GL_VERSION"),
            "glsl": i.get("GL_SHADING_LANGUAGE_VERSION"),
            "max_3d_texture_size": i.get("GL_MAX_3D_TEXTURE_SIZE"),
            "max_texture_size": i.get("GL_MAX_TEXTURE_SIZE"),
            "max_ssbo_size": i.get("GL_MAX_SHADER_STORAGE_BLOCK_SIZE"),
            "max_ssbo_bindings": i.get("GL_MAX_SHADER_STORAGE_BUFFER_BINDINGS"),
            "max_compute_ssbo_blocks": i.get("GL_MAX_COMPUTE_SHADER_STORAGE_BLOCKS"),
            "max_compute_work_group_invocations": i.get("GL_MAX_COMPUTE_WORK_GROUP_INVOCATIONS"),
            "max_compute_work_group_size": i.get("GL_MAX_COMPUTE_WORK_GROUP_SIZE"),
            "max_compute_work_group_count": i.get("GL_MAX_COMPUTE_WORK_GROUP_COUNT"),
            "max_compute_shared_memory": i.get("GL_MAX_COMPUTE_SHARED_MEMORY_SIZE"),
            "memory_bytes": self.memory_bytes,
            "memory_source": self.memory_source,
        }
        return {k: v for k, v in info.items() if v is not None}

    @property
    def memory_source(self) -> str | None:
        """Where :attr:`memory_bytes` comes from: an extension, the host (software rasterizer), or None."""
        extensions = self.ctx.extensions
        if "GL_NVX_gpu_memory_info" in extensions:
            return "GL_NVX_gpu_memory_info (dedicated video memory)"
        if "GL_ATI_meminfo" in extensions:
            return "GL_ATI_meminfo (free texture memory)"
        renderer = str(self.ctx.info.get("GL_RENDERER", "")).lower()
        if any(name in renderer for name in SOFTWARE_RENDERERS) and hasattr(os, "sysconf"):
            return "host physical memory (software rasterizer)"
        return None

    @property
    def memory_bytes(self) -> int | None:
        """The device memory the scene's resources must fit in bytes, or None where the driver does
        not tell (then only the per-object limits are checked; see glvol.render.memory)."""
        source = self.memory_source
        if source is None:
            return None
        if source.startswith("GL_NVX"):
            return self.get_integers(GL_GPU_MEMORY_INFO_DEDICATED_VIDMEM_NVX, 1)[0] * 1024
        if source.startswith("GL_ATI"):
            return self.get_integers(GL_TEXTURE_FREE_MEMORY_ATI, 4)[0] * 1024
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")

    def get_integers(self, pname: int, count: int) -> list:
        """``glGetIntegerv(pname)``: the ``count`` integers of a state moderngl does not expose."""
        import ctypes

        prototype = ctypes.CFUNCTYPE(None, ctypes.c_uint, ctypes.POINTER(ctypes.c_int))
        if self.backend == "osmesa":
            function = self.ctx.extra._library.gl_function("glGetIntegerv", None, ctypes.c_uint, ctypes.POINTER(ctypes.c_int))
        else:
            egl = ctypes.CDLL("libEGL.so.1")
            egl.eglGetProcAddress.restype = ctypes.c_void_p
            egl.eglGetProcAddress.argtypes = [ctypes.c_char_p]
            address = egl.eglGetProcAddress(b"glGetIntegerv")
            function = prototype(address) if address else None
        if function is None:
            raise UnsupportedContextError(f"{self.backend}: glGetIntegerv could not be resolved")
        values = (ctypes.c_int * count)()
        self.make_current()
        function(pname, values)
        return [int(v) for v in values]

    @property
    def max_3d_texture_size(self) -> int:
        return int(self.ctx.info["GL_MAX_3D_TEXTURE_SIZE"])

    @property
    def max_ssbo_size(self) -> int:
        return int(self.ctx.info["GL_MAX_SHADER_STORAGE_BLOCK_SIZE"])

    def make_current(self) -> None:
        """Make this context current on the calling thread, and leave it current.

        Needed when a process holds several contexts (EGL and OSMesa share one
        libglapi, so GL calls go to whichever context was made current last).
        Every public entry point that issues GL calls starts with this.
        """
        if self.backend == "osmesa":
            self.ctx.extra.make_current()
        else:
            self.ctx.mglo.__enter__()

    def release(self):
        self.ctx.release()


#: glcontext's environment variable of the EGL device; it overrides a ``device_index`` argument.
DEVICE_ENV = "GLCONTEXT_DEVICE_INDEX"
# EGL_EXT_device_query / EGL_EXT_device_drm / EGL_EXT_device_query_name string names.
_EGL_EXTENSIONS, _EGL_VENDOR, _EGL_DRM_DEVICE_FILE_EXT, _EGL_RENDERER_EXT = 0x3055, 0x3053, 0x3233, 0x335F


def egl_devices() -> list:
    """The EGL devices this process can see (``eglQueryDevicesEXT``), in the order ``device=`` indexes them.

    Returns
    -------
    list of dict
        ``index``, ``software`` (``EGL_MESA_device_software``: Mesa's llvmpipe/surfaceless device),
        ``extensions``, and where EGL reports them ``drm_file``, ``vendor``, ``renderer``. Empty when
        libEGL or EGL_EXT_device_enumeration is missing.
    """
    import ctypes

    try:
        egl = ctypes.CDLL("libEGL.so.1")
    except OSError:
        return []
    egl.eglGetProcAddress.restype = ctypes.c_void_p
    egl.eglGetProcAddress.argtypes = [ctypes.c_char_p]
    query_address = egl.eglGetProcAddress(b"eglQueryDevicesEXT")
    string_address = egl.eglGetProcAddress(b"eglQueryDeviceStringEXT")
    if not query_address:
        return []
    query = ctypes.CFUNCTYPE(ctypes.c_uint, ctypes.c_int, ctypes.POINTER(ctypes.c_void_p),
                             ctypes.POINTER(ctypes.c_int))(query_address)
    count = ctypes.c_int(0)
    if not query(0, None, ctypes.byref(count)) or count.value <= 0:
        return []
    handles = (ctypes.c_void_p * count.value)()
    if not query(count.value, handles, ctypes.byref(count)):
        return []
    string = (ctypes.CFUNCTYPE(ctypes.c_char_p, ctypes.c_void_p, ctypes.c_int)(string_address)
              if string_address else None)
    devices = []
    for index in range(count.value):
        device = {"index": index}
        for key, name in (("extensions", _EGL_EXTENSIONS), ("drm_file", _EGL_DRM_DEVICE_FILE_EXT),
                          ("vendor", _EGL_VENDOR), ("renderer", _EGL_RENDERER_EXT)):
            value = string(handles[index], name) if string is not None else None
            if value:
                device[key] = value.decode(errors="replace")
        device["software"] = "EGL_MESA_device_software" in device.get("extensions", "").split()
        devices.append(device)
    return devices


def _requested_device(device) -> int:
    """The EGL device index of ``device`` (None: glcontext's default), checked against ``GLCONTEXT_DEVICE_INDEX``."""
    from .. import validation

    env = os.environ.get(DEVICE_ENV)
    try:
        env_device = None if env in (None, "") else int(env)
    except ValueError:
        raise UnsupportedContextError(f"{DEVICE_ENV}={env!r} is not a device index (an integer >= 0)") from None
    if device is None:
        return 0 if env_device is None else env_device
    try:
        device = validation.integer(device, "GL device", lo=0)
    except validation.ValidationError as exc:
        raise UnsupportedContextError(str(exc)) from None
    if env_device is not None and env_device != device:  # glcontext would silently use the variable's device
        raise UnsupportedContextError(f"GL device {device} requested but {DEVICE_ENV}={env} selects device "
                                      f"{env_device}; unset {DEVICE_ENV} or ask for device {env_device}")
    return device


def _egl(require: int, device: int = 0):
    import moderngl

    try:
        return moderngl.create_standalone_context(require=require, backend="egl", device_index=device)
    except Exception as exc:
        if "requested device index" in str(exc):  # glcontext: "requested device index 3, but found 1 devices"
            found = len(egl_devices())
            raise UnsupportedContextError(f"EGL device {device} does not exist: this process sees {found} EGL "
                                          f"device(s), 0 to {found - 1} (glvol info lists them)") from None
        raise


def _osmesa(require: int, device: int = 0):
    from .osmesa import create_osmesa_context

    if device != 0:
        raise UnsupportedContextError(f"OSMesa has one (software) device; device {device} does not exist")
    return create_osmesa_context(require=require)


_FACTORIES = {"egl": _egl, "osmesa": _osmesa}
_shared: dict = {}


def create_context(backend: str | None = None, require: int = REQUIRED_GL, device: int | None = None) -> GLContext:
    """Make a new headless context (see module docstring for the backend and ``device`` choice)."""
    backend = (backend or os.environ.get("GLVOL_BACKEND") or "auto").lower()
    if backend not in BACKENDS:
        raise UnsupportedContextError(f"unknown GL backend {backend!r}; choose one of {BACKENDS} (--backend or GLVOL_BACKEND)")
    explicit_device = device is not None
    device = _requested_device(device)
    order = ("egl", "osmesa") if backend == "auto" else (backend,)
    failures = []
    for name in order:
        try:
            ctx = _FACTORIES[name](require, device)
        except UnsupportedContextError as exc:
            failures.append(f"{name}: {exc}")
            continue
        except Exception as exc:  # moderngl/glcontext raise plain Exceptions for missing libraries
            failures.append(f"{name}: {exc}")
            continue
        if ctx.version_code < require:
            failures.append(f"{name}: got OpenGL {ctx.version_code}, need {require} (compute shaders, SSBOs)")
            ctx.release()
            continue
        return GLContext(ctx, name, device)
    missing = [f.split(": ", 1)[1] for f in failures if "does not exist" in f]
    if missing:  # not a missing driver: the device index is wrong
        where = "" if explicit_device else f" (from {DEVICE_ENV}={os.environ.get(DEVICE_ENV)})"
        raise UnsupportedContextError(missing[0] + where)
    raise UnsupportedContextError(
        f"no OpenGL {require // 100}.{require % 100 // 10} core context could be created. "
        + "; ".join(failures)
        + ". Install Mesa's EGL and DRI drivers (apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri) "
        "or OSMesa (apt-get install libosmesa6)."
    )


def shared_context(backend: str | None = None, device: int | None = None) -> GLContext:
    """One context per backend (and EGL device) for the whole process (the API's default)."""
    key = (backend or os.environ.get("GLVOL_BACKEND") or "auto").lower()
    if device is None:
        if key not in _shared:
            _shared[key] = create_context(key)
        return _shared[key]
    if key in _shared and _shared[key].device == device:  # the default context is on this device
        return _shared[key]
    if (key, device) not in _shared:
        _shared[(key, device)] = create_context(key, device=device)
    return _shared[(key, device)]


def describe_devices() -> list:
    """:func:`egl_devices`, each with the GL vendor and renderer of a context created on it (``error`` where
    none could be; the context is released again). For ``glvol info``."""
    devices = egl_devices()
    existing = {c.device: c for c in _shared.values() if c.backend == "egl"}
    created = False
    for device in devices:
        glctx = existing.get(device["index"])  # this process's own context on that device: no second one
        if glctx is None:
            try:
                glctx = create_context("egl", device=device["index"])
            except UnsupportedContextError as exc:
                device["error"] = str(exc)
                continue
            created = True
        try:
            info = glctx.ctx.info
            device["gl_vendor"], device["gl_renderer"] = info.get("GL_VENDOR"), info.get("GL_RENDERER")
        finally:
            if glctx is not existing.get(device["index"]):
                glctx.release()
    if created and _shared:  # a new context was current last: give the thread back a shared one
        next(iter(_shared.values())).make_current()
    return devices
