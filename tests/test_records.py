"""GPU records declared once: each numpy dtype of glvol.gl.layout.RECORDS against its GLSL struct.

The GLSL struct is parsed (fields in order, with their types) and laid out by the std430 or
std140 rules of the block that holds it (OpenGL 4.3 core profile, section 7.6.2.2); names
compare as camelCase (GLSL) to snake_case (Python).
"""
from __future__ import annotations

import re

import numpy as np
import pytest

from glvol.gl import layout
from glvol.gl.shader import GLSL_ROOT, assemble
from glvol.render import records

# GLSL type -> (numpy base type, shape, base alignment, size in bytes); matrices as column vec4s.
_SCALARS = {"float": "<f4", "int": "<i4", "uint": "<u4"}
_VECTOR_PREFIX = {"": "<f4", "i": "<i4", "u": "<u4"}


def glsl_type(name: str) -> tuple:
    if name in _SCALARS:
        return _SCALARS[name], (), 4, 4
    vector = re.fullmatch(r"([iu]?)vec([234])", name)
    if vector:
        n = int(vector.group(2))
        return _VECTOR_PREFIX[vector.group(1)], (n,), (16 if n == 3 else 4 * n), 4 * n
    if name == "mat4":
        return "<f4", (4, 4), 16, 64
    raise AssertionError(f"tests/test_records.py: GLSL type {name} has no layout rule here yet")


def _strip_comments(text: str) -> str:
    return re.sub(r"//[^\n]*|/\*.*?\*/", "", text, flags=re.S)


def glsl_struct(source: str, struct: str, sizes: dict = None) -> list:
    """[(field name, GLSL type, array length or None)] of ``struct`` (or of the interface block of that
    name) in ``source``, in order; ``sizes`` gives the values of the defines that size arrays."""
    match = re.search(rf"\b(?:struct|buffer)\s+{struct}\s*\{{(.*?)\}}\s*;", _strip_comments(source), flags=re.S)
    assert match, f"no struct {struct}"
    members = []
    for declaration in filter(None, (d.strip() for d in match.group(1).split(";"))):
        for define, value in (sizes or {}).items():
            declaration = re.sub(rf"\b{define}\b", str(value), declaration)
        m = re.fullmatch(r"(\w+)\s+(\w+)\s*(?:\[\s*(\d+)\s*\])?", declaration)
        assert m, f"struct {struct}: cannot read member {declaration!r}"
        members.append((m.group(2), m.group(1), int(m.group(3)) if m.group(3) else None))
    return members


def block_rules(source: str, struct: str) -> set:
    """The layout rules (std430 / std140) of the interface blocks with members of type ``struct``, or of
    the block named ``struct``."""
    blocks = re.finditer(r"layout\s*\(\s*(std430|std140)[^)]*\)([^{;]*)\{(.*?)\}", _strip_comments(source), flags=re.S)
    return {b.group(1) for b in blocks
            if re.search(rf"\b{struct}\s+\w+", b.group(3)) or re.search(rf"\bbuffer\s+{struct}\b", b.group(2))}


def std_layout(members: list, rule: str) -> tuple:
    """([(name, base type, shape, offset)], struct size): the member offsets under ``rule``."""
    def round_up(x, a):
        return -(-x // a) * a

    offset, struct_alignment, out = 0, 4, []
    for name, type_name, count in members:
        base, shape, alignment, size = glsl_type(type_name)
        if count is not None:  # arrays: a stride of the element's alignment (std140: of a vec4)
            alignment = max(alignment, 16) if rule == "std140" else alignment
            size, shape = round_up(size, alignment) * count, (count, *shape)
        offset = round_up(offset, alignment)
        out.append((name, base, shape, offset))
        offset += size
        struct_alignment = max(struct_alignment, alignment)
    if rule == "std140":
        struct_alignment = round_up(struct_alignment, 16)
    return out, round_up(offset, struct_alignment)


def snake_case(name: str) -> str:
    return re.sub(r"(?<=[a-z0-9])(?=[A-Z])", "_", name).lower()


def assert_dtype_matches_glsl(struct, dtype, path, rule, sizes=None):
    source = (GLSL_ROOT / path).read_text()
    assert block_rules(source, struct) == {rule}, f"glsl/{path}: the blocks holding {struct} are not {rule}"
    members, size = std_layout(glsl_struct(source, struct, sizes), rule)
    assert [snake_case(name) for name, *_ in members] == list(dtype.names)
    for (name, base, shape, offset), field_name in zip(members, dtype.names):
        field_dtype, field_offset = dtype.fields[field_name][:2]
        assert (field_dtype.base.str, field_dtype.shape, field_offset) == (np.dtype(base).str, shape, offset), name
    assert dtype.itemsize == size


@pytest.mark.parametrize("struct", sorted(layout.RECORDS))
def test_record_dtype_matches_the_glsl_struct(struct):
    assert_dtype_matches_glsl(struct, *layout.RECORDS[struct])


@pytest.mark.parametrize("size", [1, 3, 4, 5, 8])
@pytest.mark.parametrize("struct", sorted(layout.SIZED_RECORDS))
def test_sized_record_dtype_matches_the_glsl_struct_for_each_size(struct, size):
    dtype_for, path, rule, define = layout.SIZED_RECORDS[struct]
    assert_dtype_matches_glsl(struct, dtype_for(size), path, rule, {define: size})


def test_the_layout_rules_give_the_known_sizes():
    # LeafRecord: 2 mat4 + 9 vec4 = 272 bytes; CsgNode: 4 ints, no padding in std430; a std140
    # array of floats has a stride of 16 bytes.
    assert layout.LEAF_RECORD.itemsize == 2 * 64 + 9 * 16
    assert std_layout([("a", "int", None), ("b", "int", None), ("c", "int", None), ("d", "int", None)],
                      "std430") == ([("a", "<i4", (), 0), ("b", "<i4", (), 4), ("c", "<i4", (), 8),
                                     ("d", "<i4", (), 12)], 16)
    assert std_layout([("x", "float", 3), ("y", "vec3", None), ("z", "float", None)], "std140")[0] == [
        ("x", "<f4", (3,), 0), ("y", "<f4", (3,), 48), ("z", "<f4", (), 60)]
    assert std_layout([("x", "float", 3)], "std430") == ([("x", "<f4", (3,), 0)], 12)


def test_no_glsl_source_defines_a_layout_constant_itself():
    # The host emits them (glvol.gl.shader.assemble); a GLSL copy would either clash or drift.
    # glsl/generated/ holds assembled programs (glvol.ad), the host's defines already in them.
    names = "|".join(layout.ALL)
    own = re.compile(rf"^\s*(?:#\s*define\s+|const\s+\w+\s+)({names})\b", re.M)
    sources = [p for p in sorted(GLSL_ROOT.rglob("*")) if p.suffix in (".glsl", ".comp", ".vert", ".frag")
               and "generated" not in p.relative_to(GLSL_ROOT).parts]
    found = [f"{p.relative_to(GLSL_ROOT)}: {m.group(1)}" for p in sources for m in own.finditer(p.read_text())]
    assert found == []


def test_record_flags_reach_the_programs_as_defines(tmp_path):
    root = tmp_path / "glsl"
    root.mkdir()
    (root / "lib").symlink_to(GLSL_ROOT / "lib")
    (root / "probe.comp").write_text('#version 430\nlayout(local_size_x = 1) in;\n#include "lib/csg.glsl"\n'
                                     "void main() { evaluateCsg(); }\n")
    text = assemble("probe.comp", {"NUM_LEAVES": 2, "HAS_CSG": 1, "NUM_CSG_NODES": 1}, root=root).text
    for name, value in {**layout.LEAF_FLAGS, **layout.CSG_OP_CODES}.items():
        if re.search(rf"\b{name}\b", text.split("#line", 1)[1]):
            assert f"#define {name} {value}\n" in text


def test_flags_are_distinct_bits_and_op_codes_cover_the_scene_ops():
    flags = list(layout.LEAF_FLAGS.values())
    assert all(f & (f - 1) == 0 for f in flags) and len(set(flags)) == len(flags)
    assert sorted(records.CSG_CODE_OF_OP.values()) == sorted(layout.CSG_OP_CODES.values())


def test_light_block_capacity_follows_the_record_size():
    assert records.MAX_LIGHTS * layout.LIGHT_RECORD.itemsize == records.MIN_UNIFORM_BLOCK_BYTES


def test_every_storage_buffer_binding_has_its_own_number():
    # Two names on one binding point would alias two buffers in any program that uses both.
    numbers = list(layout.BINDINGS.values())
    assert len(set(numbers)) == len(numbers), sorted(numbers)
