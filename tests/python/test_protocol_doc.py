"""docs/protocol.md against the Python package hmas_agent: a client built from the document.

The document is the contract for an agent that hmas did not start. This test reads its
tables — every frame (the `<!-- frame NAME size=S align=A -->` marker and the table after
it), the beat datagram, the declaration's fields, the status codes, the version in its title
— and holds the package's ctypes structures, beat encoder and declaration to them: size,
alignment, every field's offset, size, type and order. Nothing here reads the Rust sources
(iceoryx2-link/tests/protocol_doc.rs holds the same tables to the Rust definitions), so a
frame that changes on one side only fails one of the two.
"""

from __future__ import annotations

import ctypes
import re
import struct
from dataclasses import dataclass
from pathlib import Path

import pytest

from hmas_agent import frames
from hmas_agent.claim import declaration

DOC = Path(__file__).resolve().parents[2] / "docs" / "protocol.md"
MARKER = re.compile(r"<!--\s*frame\s+(\S+)\s+size=(\d+)\s+align=(\d+)\s*-->")
# The scalar types of the document, with their ctypes and byte size.
SCALARS = {
    "u8": (ctypes.c_uint8, 1),
    "u32": (ctypes.c_uint32, 4),
    "u64": (ctypes.c_uint64, 8),
    "f64": (ctypes.c_double, 8),
}
ARRAY = re.compile(r"^(u8|u32|u64|f64)(?:\[(\d+)\])?$")


@dataclass
class Row:
    offset: int
    size: int | None
    field: str
    # The type (`u64`, `f64[3]`, ...): the cell's first code span, or the cell.
    type: str
    # The whole type cell, as written.
    text: str


def text() -> str:
    return DOC.read_text(encoding="utf-8")


def cell(s: str) -> str:
    return s.strip().strip("`").strip()


def table_after(lines: list[str], start: int) -> tuple[list[str], list[list[str]]]:
    """The first Markdown table at or after line `start`: its header and rows (cells)."""
    i = start
    while i < len(lines) and not lines[i].lstrip().startswith("|"):
        i += 1
    assert i < len(lines), f"{DOC}: no table after line {start + 1}"
    block = []
    while i < len(lines) and lines[i].lstrip().startswith("|"):
        block.append([c.strip() for c in lines[i].strip().strip("|").split("|")])
        i += 1
    header, sep, *rows = block
    assert all(set(c) <= set("-: ") for c in sep), f"{DOC}: table at line {start + 1} has no separator"
    return [cell(h) for h in header], rows


def layout_rows(header: list[str], rows: list[list[str]]) -> list[Row]:
    assert header[:4] == ["offset", "size", "field", "type"], header
    out = []
    for r in rows:
        size = cell(r[1])
        code = re.match(r"\s*`([^`]*)`", r[3])
        out.append(Row(int(cell(r[0])), int(size) if size else None, cell(r[2]), code.group(1) if code else cell(r[3]), r[3]))
    return out


def doc_frames() -> dict[str, tuple[int, int, list[Row]]]:
    """Every frame the document describes: name -> (size, align, rows)."""
    lines = text().splitlines()
    found = {}
    for i, line in enumerate(lines):
        if m := MARKER.search(line):
            header, rows = table_after(lines, i + 1)
            found[m.group(1)] = (int(m.group(2)), int(m.group(3)), layout_rows(header, rows))
    return found


def section(title: str) -> list[str]:
    """The lines of the `## title` section."""
    lines = text().splitlines()
    start = next(i for i, l in enumerate(lines) if l.strip() == f"## {title}")
    end = next((i for i in range(start + 1, len(lines)) if lines[i].startswith("## ")), len(lines))
    return lines[start:end]


def package_frames() -> dict[str, type]:
    """The package's frame structures, by their iceoryx2 type name."""
    out = {}
    for v in vars(frames).values():
        if isinstance(v, type) and issubclass(v, ctypes.Structure) and hasattr(v, "type_name"):
            out[v.type_name()] = v
    return out


def ctype_of(t: str):
    m = ARRAY.match(t)
    assert m, f"{DOC}: unknown type {t!r}"
    base, _ = SCALARS[m.group(1)]
    return base * int(m.group(2)) if m.group(2) else base


def test_the_document_describes_three_frames_and_the_package_has_each() -> None:
    doc = doc_frames()
    assert set(doc) == {"hmas_AgentState", "hmas_StateHeader", "hmas_Control"}, sorted(doc)
    assert set(package_frames()) == set(doc), sorted(package_frames())


@pytest.mark.parametrize("name", sorted(doc_frames()))
def test_a_frame_is_laid_out_as_the_document_says(name: str) -> None:
    size, align, rows = doc_frames()[name]
    ty = package_frames()[name]
    assert ctypes.sizeof(ty) == size, f"{name}: size {ctypes.sizeof(ty)}, the document says {size}"
    assert ctypes.alignment(ty) == align, f"{name}: align {ctypes.alignment(ty)}, the document says {align}"
    assert [f[0] for f in ty._fields_] == [r.field for r in rows], f"{name}: fields or their order differ"
    end = 0
    for r, (field, ctype) in zip(rows, ty._fields_):
        got = getattr(ty, field)
        assert (got.offset, got.size) == (r.offset, r.size), f"{name}.{field}: at {got.offset} size {got.size}, the document says {r.offset} size {r.size}"
        want = ctype_of(r.type)
        assert ctypes.sizeof(want) == r.size, f"{DOC}: {name}.{field}: type {r.type} is not {r.size} bytes"
        assert ctype == want or (ctypes.sizeof(ctype), ctypes.alignment(ctype), getattr(ctype, "_type_", None)) == (
            ctypes.sizeof(want),
            ctypes.alignment(want),
            getattr(want, "_type_", None),
        ), f"{name}.{field}: {ctype}, the document says {r.type}"
        # No padding but the `_pad` fields: each field starts where the previous ended.
        assert r.offset == end, f"{name}.{field} starts at {r.offset}, after a gap from {end}"
        end = r.offset + r.size
    assert end == size, f"{name}: the fields end at {end}, the frame is {size} bytes"


def test_the_beat_is_encoded_as_the_document_says() -> None:
    lines = section("Beats")
    header, rows = table_after(lines, 0)
    rows = layout_rows(header, rows)
    assert [r.field for r in rows] == ["tick", "phase", "misses", "pid", "name"], rows
    b = frames.encode_beat(0x0102030405060708, frames.PHASE_WAITING, 4242, "agent-1", misses=0)
    fmt = {"u64": "<Q", "u8": "<B", "u32": "<I"}
    values = {}
    for r in rows[:-1]:
        (values[r.field],) = struct.unpack_from(fmt[r.type], b, r.offset)
        assert struct.calcsize(fmt[r.type]) == r.size, r
        assert r.size == 1 or "little-endian" in r.text, f"{DOC}: beat field {r.field}: no byte order"
    assert "UTF-8" in rows[-1].text, rows[-1]
    assert values == {"tick": 0x0102030405060708, "phase": 1, "misses": 0, "pid": 4242}
    name = rows[-1]
    assert name.size is None and name.offset == sum(r.size for r in rows[:-1]) == frames.BEAT_HEAD.size
    assert b[name.offset :].decode("utf-8") == "agent-1"
    assert frames.decode_beat(b) == (0x0102030405060708, 1, 0, 4242, "agent-1")
    # The phases: "0 computing, 1 waiting for a state, 2 done (ending)".
    described = " ".join(lines)
    for code, word in ((frames.PHASE_COMPUTING, "computing"), (frames.PHASE_WAITING, "waiting"), (frames.PHASE_DONE, "done")):
        assert re.search(rf"\b{code} {word}\b", described), (code, word)


def test_the_declaration_has_the_documented_fields() -> None:
    header, rows = table_after(section("The claim: a declaration"), 0)
    assert header == ["field", "type", "value"], header
    fields = {cell(r[0]): cell(r[1]) for r in rows}
    d = declaration("1-00000001", 1, name="law.py", version="0.1.0", language="python 3.11.7", scenario_sha256="ab" * 32)
    assert list(d) == list(fields), (list(d), list(fields))
    kinds = {"integer": int, "string": str}
    for k, t in fields.items():
        assert isinstance(d[k], kinds[t]), (k, t, d[k])
    assert d["protocol"] == frames.PROTOCOL


def test_the_version_and_the_status_codes_are_the_documents() -> None:
    assert re.search(rf"^# The agent protocol \(version {frames.PROTOCOL}\)$", text(), re.M)
    lines = text().splitlines()
    start = next(i for i, l in enumerate(lines) if l.lstrip().startswith("- `status`:"))
    end = next(i for i in range(start + 1, len(lines)) if not lines[i].startswith("  "))
    status = " ".join(l.strip() for l in lines[start:end])
    assert f"{frames.STATUS_RUNNING} the run goes on" in status, status
    assert f"{frames.STATUS_OVER} the run is over" in status, status
    assert f"{frames.STATUS_CUT_OFF} the run was cut off" in status, status
