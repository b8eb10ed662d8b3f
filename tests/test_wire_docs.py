"""The wire tables of docs/plugins.md list every byte and agree with the structs in
citlalli.startracker.wire (issue 26, point 7): read from the document, not copied."""

import re
import struct
from pathlib import Path

import pytest

from citlalli.startracker import wire

DOC = Path(__file__).resolve().parents[1] / "docs" / "plugins.md"
SIZES = {"char": 1, "uint8": 1, "uint16": 2, "uint32": 4, "uint64": 8, "int64": 8, "float64": 8}
#: record: (layout, its size in bytes, the offset its first field is at).
LAYOUTS = {
    "FRAME": (wire.FRAME_LAYOUT, wire.FRAME_HEADER_SIZE, 0),
    "FRAME extension": (
        wire.FRAME_EXTENSION_LAYOUT, wire.FRAME_EXTENSION_SIZE, wire.FRAME_HEADER_SIZE
    ),
    "OUTPUT": (wire.OUTPUT_LAYOUT, wire.OUTPUT_HEADER_SIZE, 0),
    "HELLO": (wire.HELLO_LAYOUT, wire.HELLO_HEADER_SIZE, 0),
}  # fmt: skip


def doc_table(record: str) -> tuple[str, list[tuple[int, str, str]]]:
    """The paragraph that introduces ``record``'s table (``**RECORD**`` ...) and its rows."""
    text = DOC.read_text()
    m = re.search(rf"^\*\*{record}\*\* \(.*?(?=^\|)", text, re.S | re.M)
    assert m, f"no **{record}** table in {DOC}"
    rows = []
    for line in text[m.end() :].splitlines():
        if not line.startswith("|"):
            break
        cells = [c.strip() for c in line.strip("|").split("|")]
        if cells[0] in ("offset", "---"):
            continue
        rows.append((int(cells[0]), cells[1], cells[2].strip("`")))
    return m.group(0), rows


def count(typ: str) -> tuple[str, int]:
    base, n = re.fullmatch(r"(\w+?)(?:\[(\d+)\])?", typ).groups()
    return base, int(n or 1)


def names(field: str) -> list[tuple[str, int]]:
    out = []
    for name in field.split(","):
        base, n = re.fullmatch(r"\s*(\w+)(?:\[(\d+)\])?\s*", name).groups()
        out.append((base, int(n or 1)))
    return out


@pytest.mark.parametrize("record", sorted(LAYOUTS))
def test_the_docs_table_lists_every_byte_as_the_struct_has_it(record):
    layout, size, start = LAYOUTS[record]
    intro, rows = doc_table(record)
    assert f"{size} bytes" in intro  # the size the text states
    # The document's rows are the code's rows: offsets, types and field names.
    assert [(o, t, f) for o, t, f in rows] == [(o, t, f) for o, t, f in layout]
    # They cover the record byte for byte, without gaps or overlaps ...
    offset = start  # the extension's rows continue the FRAME header's offsets
    for o, typ, field in rows:
        assert o == offset, f"{record}: a field at {o}, the previous one ends at {offset}"
        base, n = count(typ)
        if base != "char":  # every value of an array is named, with its count
            assert sum(k for _, k in names(field)) == n, (record, field)
        offset += SIZES[base] * n
    assert offset == start + size
    # ... and the struct built from them packs each field at the offset the table gives.
    st = struct.Struct(wire.layout_format(layout))
    assert st.size == size
    fmt = wire.layout_format(layout)[1:]
    codes = re.findall(r"(\d*)([a-zA-Z])", fmt)
    assert len(codes) == len(rows)
    for k, (o, _, _) in enumerate(rows):
        prefix = "<" + "".join(a + b for a, b in codes[:k])
        assert start + struct.calcsize(prefix) == o


def test_the_struct_sizes_the_code_uses_are_the_tables():
    assert (wire.FRAME_HEADER_SIZE, wire.OUTPUT_HEADER_SIZE, wire.HELLO_HEADER_SIZE) == (
        368,
        168,
        368,
    )
    assert wire.FRAME_EXTENSION_SIZE == 24


def test_the_reasons_the_docs_allow_are_the_ones_the_decoder_allows():
    _, rows = doc_table("OUTPUT")
    reason_row = next(r for r in rows if r[2] == "reason")
    text = DOC.read_text()
    line = next(x for x in text.splitlines() if x.startswith("| 16 | char[24] | `reason`"))
    listed = re.findall(r"`([A-Z_]+)`", line.split("one of:")[1])
    assert reason_row and listed == list(wire.REPLY_REASONS)


def test_the_flags_and_kinds_the_docs_name_are_the_codes():
    text = DOC.read_text()
    flags = next(x for x in text.splitlines() if x.startswith("| 20 | uint32 | `flags`"))
    listed = flags.split("|")[4].strip()
    pairs = {int(k): v.strip() for k, v in re.findall(r"(\d+) ([A-Za-z ]+)", listed)}
    assert pairs == {
        wire.F_GYRO: "gyro rate", wire.F_PRIOR: "prior attitude", wire.F_SUN: "Sun",
        wire.F_MOON: "Moon", wire.F_POSITION: "position",
        wire.F_SHARED: "pixels in the shared frame file", wire.F_VELOCITY: "observer velocity",
    }  # fmt: skip
    kinds = next(x for x in text.splitlines() if x.startswith("| 6 | uint16 | `kind`"))
    assert f"{wire.KIND_FRAME} FRAME, {wire.KIND_END} END, {wire.KIND_HELLO} HELLO" in kinds
    hello = dict(doc_table("HELLO")[1][k][::-2] for k in range(len(wire.HELLO_LAYOUT)))
    assert hello["tracker_flags"] == 300 and wire.T_ABERRATION == 1


def test_the_versions_the_docs_name_are_the_ones_spoken():
    text = DOC.read_text()
    row = next(x for x in text.splitlines() if x.startswith("| 4 | uint16 | `version` | the "))
    listed = [int(v) for v in re.findall(r"\d+", row.split("|")[4])]
    assert listed == list(wire.VERSIONS) and wire.VERSION == max(wire.VERSIONS) == 3
    assert wire.VELOCITY_VERSION == 3 and "**Version 3**" in text
