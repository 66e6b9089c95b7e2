"""Read the text of a foxglove.GeoJSON payload (protobuf wire format) without the protobuf package.

foxglove-sdk writes the map's GeoJSON messages as protobuf: one message with a single string field, `geojson` (field
1). Only the offline report reads them back (the fence a recording carries), and protobuf is not a runtime
dependency, so this reads the wire format directly: varint keys, field 1's length-delimited bytes (the last one
wins, as protobuf's parsers do), every other field skipped by its wire type. Checked against the protobuf package's
parser in tests/contract/test_foxglove_geojson_wire.py.
"""

from __future__ import annotations

GEOJSON_FIELD = 1
MAX_VARINT_BYTES = 10  # a 64-bit varint
MAX_FIELD_NUMBER = 2**29 - 1  # protobuf's largest field number: a key beyond it is not a message


def _varint(data: bytes, pos: int) -> tuple[int, int]:
    value = shift = 0
    for i in range(MAX_VARINT_BYTES):
        if pos + i >= len(data):
            raise ValueError("truncated varint")
        b = data[pos + i]
        value |= (b & 0x7F) << shift
        if b < 0x80:
            return value, pos + i + 1
        shift += 7
    raise ValueError("varint longer than 10 bytes")


def geojson_text(data: bytes) -> str:
    """The `geojson` string of a foxglove.GeoJSON payload ("" when absent, as protobuf reads a missing field);
    ValueError for bytes that are not such a message (truncated, a bad wire type, not UTF-8)."""
    pos, text = 0, b""
    while pos < len(data):
        key, pos = _varint(data, pos)
        field, wire = key >> 3, key & 7
        if not 0 < field <= MAX_FIELD_NUMBER:
            raise ValueError(f"field number {field} outside 1..{MAX_FIELD_NUMBER}")
        if wire == 0:
            _v, pos = _varint(data, pos)
        elif wire == 1 or wire == 5:
            pos += 8 if wire == 1 else 4
        elif wire == 2:
            size, pos = _varint(data, pos)
            if pos + size > len(data):
                raise ValueError("truncated field")
            if field == GEOJSON_FIELD:
                text = data[pos:pos + size]
            pos += size
        else:
            raise ValueError(f"wire type {wire} (groups are not used by foxglove.GeoJSON)")
        if pos > len(data):
            raise ValueError("truncated field")
    try:
        return text.decode("utf-8")
    except UnicodeDecodeError:
        raise ValueError("geojson is not UTF-8") from None
