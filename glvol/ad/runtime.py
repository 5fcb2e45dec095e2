"""Running kernels and their adjoints through moderngl."""
from __future__ import annotations

import numpy as np

from ..errors import ADError


def compile_compute(glctx, text: str, name: str = "<glvol.ad>"):
    """Compile a self-contained compute source in ``glctx``'s program cache (by source hash).

    ``glctx`` is a :class:`glvol.gl.context.GLContext`; a compile error is a ShaderError with
    the driver's log mapped onto the source's lines.
    """
    return glctx.programs.compute_source(text, name)[0]


def _moderngl(ctx):
    return getattr(ctx, "ctx", ctx)


def dispatch(ctx, text: str, groups, uniforms=None, buffers=None, textures=None, read=()):
    """Run ``text`` on ``groups`` work groups; return {binding: float32 array} for ``read``.

    Parameters
    ----------
    ctx : GLContext (its program cache compiles ``text``)
    uniforms : dict name -> value (mat3/mat4 column-major tuples, as moderngl takes them)
    buffers : dict binding -> (n,) array (uploaded as float32, or int32/uint32 as given) or byte size
    textures : dict sampler uniform name -> moderngl texture
    read : bindings to read back as float32
    """
    mctx = _moderngl(ctx)
    prog = compile_compute(ctx, text)
    for name, value in (uniforms or {}).items():
        if name in prog:
            prog[name].value = value
    for unit, (name, tex) in enumerate(sorted((textures or {}).items())):
        tex.use(location=unit)
        if name in prog:
            prog[name].value = unit
    made = {}
    for binding, data in (buffers or {}).items():
        if isinstance(data, int):
            buf = mctx.buffer(reserve=max(4, data))
        else:
            arr = np.ascontiguousarray(data)
            if arr.dtype.kind == "f":
                arr = arr.astype(np.float32)
            buf = mctx.buffer(arr.tobytes() if arr.size else b"\0\0\0\0")
        buf.bind_to_storage_buffer(binding)
        made[binding] = buf
    prog.run(*groups)
    mctx.memory_barrier()
    out = {b: np.frombuffer(made[b].read(), dtype=np.float32).copy() for b in read}
    for buf in made.values():
        buf.release()
    return out


def run_adjoint(ctx, adjoint, groups, seeds: dict, uniforms=None, buffers=None, textures=None) -> dict:
    """Run an :class:`~glvol.ad.AdjointKernel`; return {uniform: gradient (float64 array)}.

    ``seeds`` maps each output array to its adjoint (d objective / d output element).
    Gradients of vectors are (n,) in x, y, z, w order, of matrices (n*n,) column-major.
    Works for both ``ADOptions.partials`` layouts (the rows are added in float64).
    """
    return {name: rows.sum(axis=0) for name, rows in
            run_adjoint_rows(ctx, adjoint, groups, seeds, uniforms, buffers, textures).items()}


def run_adjoint_rows(ctx, adjoint, groups, seeds: dict, uniforms=None, buffers=None, textures=None) -> dict:
    """Like :func:`run_adjoint`, but return the rows before the host's sum: {uniform: (rows, n) float64}.

    Rows are work groups (``partials="group"``, in ``gl_WorkGroupID`` order, x fastest) or
    invocations (``partials="invocation"``: linear global invocation index, x fastest over
    ``groups * local_size``), as the kernel wrote them.
    """
    groups = tuple(int(g) for g in groups) + (1,) * (3 - len(groups))
    n_rows = groups[0] * groups[1] * groups[2]
    if adjoint.options.partials == "invocation":
        n_rows *= adjoint.group_size
    bufs = dict(buffers or {})
    for name, binding in adjoint.seed_bindings.items():
        if name not in seeds:
            raise ADError(f"no seed for output '{name}'; pass seeds={{'{name}': array}}")
        bufs[binding] = np.asarray(seeds[name], dtype=np.float32)
    bufs[adjoint.partials_binding] = n_rows * adjoint.param_count * 4
    out = dispatch(ctx, adjoint.source, groups, uniforms, bufs, textures, read=(adjoint.partials_binding,))
    rows = out[adjoint.partials_binding][: n_rows * adjoint.param_count].reshape(n_rows, adjoint.param_count)
    rows = rows.astype(np.float64)
    return {p.name: rows[:, p.offset:p.offset + p.size] for p in adjoint.params}


def run_tangent(ctx, tangent, groups, count: int, uniforms=None, buffers=None, textures=None) -> dict:
    """Run a :class:`~glvol.ad.TangentKernel`; return {output: (values (count,), tangents (count, directions))}.

    ``count`` is the number of elements of each output array read back; the output arrays are
    allocated here (their bindings must not be in ``buffers``). Tangent column j is the derivative
    along direction j (:attr:`TangentKernel.params` in slot order), as float64.
    """
    groups = tuple(int(g) for g in groups) + (1,) * (3 - len(groups))
    kernel = tangent.output_bindings
    bufs = dict(buffers or {})
    n = tangent.direction_count
    for name, binding in kernel.items():
        bufs[binding] = max(4, 4 * count)
        bufs[tangent.tangent_bindings[name]] = max(4, 4 * count * n)
    read = tuple(kernel.values()) + tuple(tangent.tangent_bindings[name] for name in kernel)
    out = dispatch(ctx, tangent.source, groups, uniforms, bufs, textures, read=read)
    return {name: (out[b][:count].astype(np.float64),
                   out[tangent.tangent_bindings[name]][:count * n].reshape(count, n).astype(np.float64))
            for name, b in kernel.items()}


def value_gradient(data) -> np.ndarray:
    """RGBA texels for the tangent mode's ``volume_gradient="precomputed"``: RGB = :func:`volume_gradient`, A = data.

    Parameters
    ----------
    data : (D, H, W) float array, ``data[z, y, x]`` as uploaded to the sampler3D.

    Returns
    -------
    (D, H, W, 4) float32, to upload as an RGBA32F texture (one fetch gives the filtered value and
    gradient; the adjoint's "precomputed" mode reads its RGB alike).
    """
    g = volume_gradient(data)
    return np.concatenate([g, np.asarray(data, dtype=np.float32)[..., None]], axis=-1)


def volume_gradient(data) -> np.ndarray:
    """Gradient volume for ``volume_gradient="precomputed"``.

    Parameters
    ----------
    data : (D, H, W) float array, ``data[z, y, x]`` as uploaded to the sampler3D.

    Returns
    -------
    (D, H, W, 3) float32: d value / d p_tex along texture x, y, z (central differences
    inside, one-sided at the border), to upload as an RGB32F texture.
    """
    data = np.asarray(data, dtype=np.float64)
    if data.ndim != 3:
        raise ADError(f"volume_gradient needs a (D, H, W) array, got shape {data.shape}")
    gz, gy, gx = np.gradient(data)
    d, h, w = data.shape
    return np.stack([gx * w, gy * h, gz * d], axis=-1).astype(np.float32)
