"""Shader assembly: include guards, the preprocessor's errors and line map, conditionals, specialization."""
import re
from pathlib import Path

import pytest

import glvol
from glvol.errors import ShaderError
from glvol.gl import layout
from glvol.gl.preprocess import Conditionals, evaluate, line_directive, line_origin, parse_directive
from glvol.gl.shader import GLSL_ROOT, assemble
from glvol.render.records import gpu_leaf_order
from glvol.scene import Difference, Leaf, Material, Mesh, Phong, Scene, Surface

from scenes import blob_volume, cool_tf, look_at, multi_volume_csg_scene, ramp_volume, warm_tf

HEADERS = sorted(p.relative_to(GLSL_ROOT).as_posix() for p in (GLSL_ROOT / "lib").glob("*.glsl"))
# Defines a header may need to compile on its own (only those it mentions are passed).
STANDALONE_DEFINES = {"NUM_LEAVES": 2, "NUM_VOLUMES": 1, "NUM_LIGHTS": 1, "HAS_CSG": 1, "NUM_CSG_NODES": 1}


def _tmp_root(tmp_path, files: dict) -> Path:
    root = tmp_path / "glsl"
    (root / "lib").mkdir(parents=True)
    for name, text in files.items():
        (root / name).write_text(text)
    return root


@pytest.mark.parametrize("header", HEADERS)
def test_every_header_has_an_include_guard(header):
    lines = [l for l in (GLSL_ROOT / header).read_text().splitlines() if l.strip() and not l.startswith("//")]
    guard = re.match(r"#ifndef (GLVOL_\w+_GLSL)$", lines[0])
    assert guard and lines[1] == f"#define {guard.group(1)}" and lines[-1] == "#endif", header


@pytest.mark.parametrize("header", HEADERS)
def test_every_header_compiles_on_its_own(glctx, header, tmp_path):
    root = _tmp_root(tmp_path, {"entry.comp": f'#version 430\nlayout(local_size_x = 1) in;\n#include "{header}"\nvoid main() {{}}\n'})
    (root / "lib").rmdir()
    (root / "lib").symlink_to(GLSL_ROOT / "lib")
    text = assemble("entry.comp", root=root).text
    defines = {k: v for k, v in STANDALONE_DEFINES.items() if re.search(rf"\b{k}\b", text)}
    glctx.ctx.compute_shader(assemble("entry.comp", defines, root=root).text).release()


def test_preprocessor_reports_cycles_missing_files_and_unused_defines(tmp_path):
    root = _tmp_root(tmp_path, {
        "a.comp": '#version 430\n#include "lib/b.glsl"\nvoid main() {}\n',
        "lib/b.glsl": '#include "lib/c.glsl"\n',
        "lib/c.glsl": '#include "lib/b.glsl"\n',
        "missing.comp": '#version 430\n#include "lib/nope.glsl"\n',
        "plain.comp": "#version 430\nvoid main() {}\n",
        "noversion.comp": "void main() {}\n",
    })
    with pytest.raises(ShaderError, match=r"cycle: a.comp -> lib/b.glsl -> lib/c.glsl -> lib/b.glsl"):
        assemble("a.comp", root=root)
    with pytest.raises(ShaderError, match=r"not found: glsl/lib/nope.glsl \(included from missing.comp\)"):
        assemble("missing.comp", root=root)
    with pytest.raises(ShaderError, match=r"\['TYPO'\] are not used"):
        assemble("plain.comp", {"TYPO": 1}, root=root)
    with pytest.raises(ShaderError, match="must start with #version"):
        assemble("noversion.comp", root=root)
    with pytest.raises(ShaderError, match="redefine layout constants"):
        assemble("plain.comp", {"RAY_GROUP_SIZE": 1}, root=root).text  # noqa: B018


def test_compile_errors_point_at_the_source_file_and_line(glctx, tmp_path, monkeypatch):
    root = _tmp_root(tmp_path, {
        "entry.comp": '#version 430\nlayout(local_size_x = 1) in;\n#include "lib/broken.glsl"\nvoid main() { f(); }\n',
        "lib/broken.glsl": "// a comment\nvoid f() {\n    undefined_name = 1;\n}\n",
    })
    monkeypatch.setattr("glvol.gl.shader.GLSL_ROOT", root)
    from glvol.gl.shader import ProgramCache

    with pytest.raises(ShaderError, match=r"glsl/lib/broken.glsl:3"):
        ProgramCache(glctx.ctx).compute("entry.comp")


def kept_lines(text: str) -> list:
    """The code lines the conditionals keep of ``text``."""
    conditionals, kept = Conditionals(), []
    for line in text.splitlines():
        directive = parse_directive(line)
        if directive is None:
            kept += [line] if conditionals.active else []
        elif not conditionals.apply(directive):
            raise AssertionError(f"not a conditional or macro directive: {line}")
    conditionals.close()
    return kept


def test_conditionals_take_one_branch_and_skip_conditions_in_disabled_blocks():
    text = ("#define N 3\n#if N > 4\nno\n#elif N == 3 && !defined(M)\nyes1\n#else\nno\n#endif\n"
            "#if 0\n#if UNDEFINED_BUT_NOT_EVALUATED\nno\n#else\nno\n#endif\n#define M 1\n#endif\n"
            "#ifndef M\nyes2\n#endif\n#undef N\n#ifdef N\nno\n#endif\n#  if defined N || (7 / 2 == 3) // why\nyes3\n#endif")
    assert kept_lines(text) == ["yes1", "yes2", "yes3"]


@pytest.mark.parametrize("expression, value", [
    ("A && !B", 1), ("A + 2 * 3", 7), ("(A + 2) * 3", 9), ("-7 / 2", -3), ("-7 % 2", -1), ("0x10u >> 2", 4),
    ("~0", -1), ("C", 1), ("defined(C) && defined D", 0), ("A < 2 == 1", 1), ("1 || 0 && 0", 1)])
def test_if_expressions_follow_glsl_precedence(expression, value):
    assert evaluate(expression, {"A": "1", "B": "0", "C": "A"}) == value


@pytest.mark.parametrize("text, message", [
    ("#if TYPO\n#endif", r"'TYPO' is not a defined macro"),
    ("#define A x\n#if A\n#endif", r"'x' is not a defined macro"),
    ("#if 1.0\n#endif", r"integer expressions only"),
    ("#if 1 / 0\n#endif", r"division by zero"),
    ("#else", r"#else without #if"),
    ("#endif", r"#endif without #if"),
    ("#if 1\n#else\n#elif 1\n#endif", r"#elif after #else"),
    ("#ifdef X", r"#if without #endif"),
    ("#define F(x) x", r"only object-like"),
])
def test_conditionals_reject_what_glsl_rejects(text, message):
    with pytest.raises(ShaderError, match=message):
        kept_lines(text)


def test_line_map_round_trips_the_file_table():
    files = ("a.comp", "lib/b.glsl")
    directive = parse_directive(line_directive(1, 42))
    number, source = (int(word) for word in directive.argument.split())
    assert directive.name == "line" and line_origin(number, files, source) == ("glsl/lib/b.glsl", 42)
    assert line_origin(number, files) == ("glsl/lib/b.glsl", 42)  # drivers that drop the source number
    assert line_origin(7, files, 1) == ("glsl/lib/b.glsl", 7) and line_origin(7, files) == ("glsl/a.comp", 7)


def test_layout_constants_are_emitted_only_where_used(tmp_path):
    root = _tmp_root(tmp_path, {"x.comp": "#version 430\nlayout(local_size_x = RAY_GROUP_SIZE) in;\nvoid main() {}\n"})
    text = assemble("x.comp", root=root).text
    assert f"#define RAY_GROUP_SIZE {layout.WORK_GROUPS['RAY_GROUP_SIZE']}" in text
    assert "BINDING_LEAVES" not in text
    assert text.splitlines()[0] == "#version 430"


# --- specialization: only what the scene uses ----------------------------------------------


def _kernel_source(scene, **options):
    r = glvol.FragmentListRenderer(scene, glvol.RenderOptions(**options))
    try:
        return r.shader_source(look_at((0, 0, 0), size=8))
    finally:
        r.release()


def test_plain_volume_scene_compiles_no_csg_no_lighting_no_materials(glctx):
    src = _kernel_source(Scene([Leaf(volume=ramp_volume(8), transfer_function=warm_tf())]))
    assert "#define HAS_CSG 0" in src and "#define NUM_LIGHTS 0" in src
    assert "#define HAS_MATERIALS 0" in src and "#define HAS_SURFACES 0" in src and "#define HAS_VOLUME_SHADING 0" in src
    assert "#define NUM_VOLUMES 1" in src and "#define NUM_LEAVES 1" in src
    assert "NUM_CSG_NODES" not in src.split("#line")[0]  # no CSG node count in the header
    assert "#include" not in src


def test_specialization_follows_the_scene(glctx):
    scene = multi_volume_csg_scene()
    src = _kernel_source(scene)
    header = src.split("#line")[0]
    assert "#define HAS_CSG 1" in header and "#define NUM_CSG_NODES 3" in header
    assert f"#define NUM_LEAVES {len(scene.leaves())}" in header
    assert "#define NUM_VOLUMES 3" in header and "#define HAS_SURFACES 1" in header
    assert f"#define NUM_LIGHTS {len(scene.lights)}" in header
    mip = _kernel_source(Scene([Leaf(volume=blob_volume(8), transfer_function=cool_tf())]), mode="mip")
    assert "#define MODE_MIP 1" in mip
    shaded = _kernel_source(Scene([Leaf(volume=blob_volume(8), transfer_function=cool_tf(), shading=Phong())]))
    assert "#define HAS_VOLUME_SHADING 1" in shaded and "#define NUM_LIGHTS 1" in shaded
    exact = _kernel_source(scene, exact_fragments=True, max_fragments=16)
    assert "#define EXACT_FRAGMENTS 1" in exact and "#define MAX_FRAGMENTS 16" in exact


def test_programs_are_cached_by_source(glctx):
    scene = Scene([Leaf(volume=ramp_volume(8), transfer_function=warm_tf())])
    cam = look_at((0, 0, 0), size=8)
    glvol.render(scene, cam)
    before = glctx.programs.compiles
    glvol.render(Scene([Leaf(volume=ramp_volume(10), transfer_function=cool_tf())]), cam)
    assert glctx.programs.compiles == before  # same specialization, same source, no compile


def test_gpu_leaf_order_puts_volumes_first():
    box = Leaf(material=Material(), boundary=Mesh.box((0, 0, 0), (1, 1, 1)), name="m")
    vol = Leaf(volume=ramp_volume(8), transfer_function=warm_tf(), name="v")
    assert [l.name for l in gpu_leaf_order(Scene([Difference(box, vol)]))] == ["v", "m"]


def test_generated_sources_share_the_program_cache_and_its_error_mapping(glctx):
    text = "#version 430\nlayout(local_size_x = 1) in;\nvoid main() {}\n"
    first, _ = glctx.programs.compute_source(text, "generated/empty")
    again, _ = glctx.programs.compute_source(text, "generated/empty")
    assert first is again  # one compile per source text
    with pytest.raises(glvol.ShaderError, match=r"generated/broken:3: .*undeclared"):
        glctx.programs.compute_source("#version 430\nlayout(local_size_x = 1) in;\nvoid main() { float x = y; }\n",
                                      "generated/broken")
