"""Headless OpenGL 4.3 contexts: EGL by default, OSMesa as the second backend.

Choose with ``backend=`` or the ``GLVOL_BACKEND`` environment variable
(``egl`` | ``osmesa`` | ``auto``; auto tries EGL, then OSMesa).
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
    programs: ProgramCache = field(init=False)

    def __post_init__(self):
        self.programs = ProgramCache(self.ctx)

    @property
    def info(self) -> dict:
        i = self.ctx.info
        info = {
            "backend": self.backend,
            "vendor": i.get("GL_VENDOR"),
            "renderer": i.get("GL_RENDERER"),
            "version": i.get("GL_VERSION"),
            "glsl": i.get("GL_SHADING_LANGUAGE_VERSION"),
            "max_3d_texture_size": i.get("GL_MAX_3D_TEXTURE_SIZE"),
            "max_texture_size": i.get("GL_MAX_TEXTURE_SIZE"),
            "max_ssbo_size": i.get("GL_MAX_SHADER_STORAGE_BLOCK_SIZE"),
            "max_ssbo_bindings": i.get("GL_MAX_SHADER_STORAGE_BUFFER_BINDINGS"),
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


def _egl(require: int):
    import moderngl

    return moderngl.create_standalone_context(require=require, backend="egl")


def _osmesa(require: int):
    from .osmesa import create_osmesa_context

    return create_osmesa_context(require=require)


_FACTORIES = {"egl": _egl, "osmesa": _osmesa}
_shared: dict = {}


def create_context(backend: str | None = None, require: int = REQUIRED_GL) -> GLContext:
    """Make a new headless context (see module docstring for the backend choice)."""
    backend = (backend or os.environ.get("GLVOL_BACKEND") or "auto").lower()
    if backend not in BACKENDS:
        raise UnsupportedContextError(f"unknown GL backend {backend!r}; choose one of {BACKENDS} (--backend or GLVOL_BACKEND)")
    order = ("egl", "osmesa") if backend == "auto" else (backend,)
    failures = []
    for name in order:
        try:
            ctx = _FACTORIES[name](require)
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
        return GLContext(ctx, name)
    raise UnsupportedContextError(
        f"no OpenGL {require // 100}.{require % 100 // 10} core context could be created. "
        + "; ".join(failures)
        + ". Install Mesa's EGL and DRI drivers (apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri) "
        "or OSMesa (apt-get install libosmesa6)."
    )


def shared_context(backend: str | None = None) -> GLContext:
    """One context per backend for the whole process (the API's default)."""
    key = (backend or os.environ.get("GLVOL_BACKEND") or "auto").lower()
    if key not in _shared:
        _shared[key] = create_context(key)
    return _shared[key]
