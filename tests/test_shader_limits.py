"""Storage-block limits: a program that needs more storage-buffer bindings or blocks than the
context offers is refused before the build, in one line naming the file, the block and the GL limit.

OpenGL 4.3 guarantees 8 bindings and 8 compute-shader blocks; llvmpipe offers 80 and 16. The
tests shrink the limits by wrapping the moderngl context (as tests/test_gpu_lines.py does).
"""
import pytest

from glvol.errors import DeviceLimitError
from glvol.gl.shader import GLSL_ROOT, ProgramCache, assemble, storage_blocks

from test_shaders import _tmp_root


class SmallerLimits:
    """A moderngl context whose ``info`` reports smaller limits than the driver's."""

    def __init__(self, ctx, **limits):
        self._ctx = ctx
        self._limits = limits

    def __getattr__(self, name):
        return getattr(self._ctx, name)

    @property
    def info(self):
        return {**self._ctx.info, **self._limits}


def _programs(glctx, **limits) -> ProgramCache:
    """A fresh program cache (nothing compiled yet) on ``glctx`` with ``limits`` patched into its info."""
    return ProgramCache(SmallerLimits(glctx.ctx, **limits))


# A kernel whose block at binding 41 sits in a block the preprocessor may disable.
GUARDED_KERNEL = """#version 430
layout(local_size_x = 1) in;
layout(std430, binding = 1) buffer Kept { uint kept[]; };
#if {condition}
layout(std430, binding = 41) buffer Guarded { uint guarded[]; };
#endif
void main() { kept[0] = 1u; }
"""


def test_a_kernel_with_a_binding_above_the_device_limit_is_refused_in_one_line(glctx):
    with pytest.raises(DeviceLimitError) as refused:
        _programs(glctx, GL_MAX_SHADER_STORAGE_BUFFER_BINDINGS=8).compute("bvh/ray_hits.comp", {})
    message = str(refused.value)
    assert "\n" not in message
    assert message.startswith("glsl/lib/bvh.glsl:39: storage block BvhNodes uses binding 25 (BINDING_BVH_NODES)")
    assert message.endswith("GL_MAX_SHADER_STORAGE_BUFFER_BINDINGS = 8 (bindings 0 to 7)")


def test_a_literal_binding_of_a_generated_kernel_is_checked_too(glctx):
    name = "generated/drr/drr_adjoint_central.comp"
    text = (GLSL_ROOT / name).read_text()  # binding = 18, 19, 20 written as numbers
    with pytest.raises(DeviceLimitError, match=r"storage block AdSeed_drr uses binding 18, but this device has "
                                               r"GL_MAX_SHADER_STORAGE_BUFFER_BINDINGS = 18 \(bindings 0 to 17\)$"):
        _programs(glctx, GL_MAX_SHADER_STORAGE_BUFFER_BINDINGS=18).compute_source(text, name)


def test_a_kernel_with_more_blocks_than_the_compute_stage_allows_is_refused_in_one_line(glctx):
    with pytest.raises(DeviceLimitError) as refused:  # the BVH query kernel declares 9 blocks
        _programs(glctx, GL_MAX_COMPUTE_SHADER_STORAGE_BLOCKS=8).compute("bvh/ray_hits.comp", {})
    message = str(refused.value)
    assert "\n" not in message
    assert message.startswith("glsl/bvh/ray_hits.comp: the compute shader declares 9 storage blocks (BvhNodes, ")
    assert message.endswith("but this device has GL_MAX_COMPUTE_SHADER_STORAGE_BLOCKS = 8")


def test_a_graphics_program_is_checked_per_stage(glctx):
    # the GPU feature lines' program: features/segments.vert reads 3 storage blocks, its fragment shader none
    blocks = storage_blocks(assemble("features/segments.vert"))
    assert len(blocks) == 3
    with pytest.raises(DeviceLimitError, match=r"^glsl/features/segments.vert: the vertex shader declares 3 storage "
                                               r"blocks .* GL_MAX_VERTEX_SHADER_STORAGE_BLOCKS = 2$"):
        _programs(glctx, GL_MAX_VERTEX_SHADER_STORAGE_BLOCKS=2).graphics("features/segments.vert",
                                                                         "adaptive/feature_color.frag")


def test_a_graphics_program_above_the_combined_block_limit_is_refused(glctx):
    with pytest.raises(DeviceLimitError, match=r"^glsl/features/segments.vert, glsl/adaptive/feature_color.frag: the "
                                               r"program declares 3 storage blocks in all stages, but this device has "
                                               r"GL_MAX_COMBINED_SHADER_STORAGE_BLOCKS = 2$"):
        _programs(glctx, GL_MAX_COMBINED_SHADER_STORAGE_BLOCKS=2).graphics("features/segments.vert",
                                                                           "adaptive/feature_color.frag")


@pytest.mark.parametrize("condition, defines", [("0", {}), ("FEATURE", {"FEATURE": 0})])
def test_a_binding_in_a_disabled_if_block_does_not_count(glctx, tmp_path, monkeypatch, condition, defines):
    root = _tmp_root(tmp_path, {"entry.comp": GUARDED_KERNEL.replace("{condition}", condition)})
    monkeypatch.setattr("glvol.gl.shader.GLSL_ROOT", root)
    programs = _programs(glctx, GL_MAX_SHADER_STORAGE_BUFFER_BINDINGS=8)
    programs.compute("entry.comp", defines)
    assert programs.compiles == 1


def test_the_same_binding_in_an_enabled_if_block_is_refused(glctx, tmp_path, monkeypatch):
    root = _tmp_root(tmp_path, {"entry.comp": GUARDED_KERNEL.replace("{condition}", "FEATURE")})
    monkeypatch.setattr("glvol.gl.shader.GLSL_ROOT", root)
    with pytest.raises(DeviceLimitError, match=r"^glsl/entry.comp:5: storage block Guarded uses binding 41, "):
        _programs(glctx, GL_MAX_SHADER_STORAGE_BUFFER_BINDINGS=8).compute("entry.comp", {"FEATURE": 1})


def test_a_block_after_an_include_inside_a_disabled_if_is_located_in_its_own_file(tmp_path):
    root = _tmp_root(tmp_path, {
        "entry.comp": '#version 430\nlayout(local_size_x = 1) in;\n#if 0\n#include "lib/a.glsl"\n#endif\n'
                      'layout(std430, binding = 3) buffer After { uint after[]; };\nvoid main() {}\n',
        "lib/a.glsl": "#ifndef A_GLSL\n#define A_GLSL\n// a\n// b\n#endif\n",
    })
    [block] = storage_blocks(assemble("entry.comp", root=root))
    assert (block.name, block.binding, block.where) == ("After", 3, "glsl/entry.comp:6")


def test_blocks_are_found_across_lines_and_comments_with_their_array_size(tmp_path):
    root = _tmp_root(tmp_path, {"entry.comp": (
        "#version 430\n#define BASE 4\nlayout(local_size_x = 1) in;\n"
        "/* layout(std430, binding = 60) buffer Commented { uint c[]; }; */\n"
        "layout(std430,\n       binding = BASE + 1) // the base's next\n    readonly buffer Split {\n"
        "    uint split[];\n} splits[3];\nvoid main() {}\n")})
    [block] = storage_blocks(assemble("entry.comp", root=root))
    assert (block.name, block.binding, block.expression, block.count, block.where) == (
        "Split", 5, "BASE + 1", 3, "glsl/entry.comp:7")


def test_glvol_info_reports_the_storage_limits(glctx):
    info = glctx.info
    assert info["max_ssbo_bindings"] == glctx.ctx.info["GL_MAX_SHADER_STORAGE_BUFFER_BINDINGS"]
    assert info["max_compute_ssbo_blocks"] == glctx.ctx.info["GL_MAX_COMPUTE_SHADER_STORAGE_BLOCKS"]
