"""The radio encoding of the aircraft-to-GCS hop: one compact binary batch per scan instead of one JSON message per
sample (~190 bytes each). Pure (no Zenoh).

Entry: `encode_batch`, `decode_batch`. Rationale and rules: docs/ARCHITECTURE.md, "Module notes".
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from rssiloc.schemas.messages import BY_NAME, RssiSample
from rssiloc.schemas.validation import MAX_PAYLOAD_BYTES, MessageError, decode

FORMAT = 1
DEG_E7 = 1e7  # lat/lon units per degree (MAVLink degE7)
MM = 1000.0  # altitude units per metre
CENTI = 100.0  # RSSI units per dB; attitude units per degree
MASK_CHANNELS = 8  # channels 0-7 (RSSI_SCAN's) travel in a bit mask; others with their number

Row = tuple[int, float, float, float, float, float | None, float | None, float | None]


class RadioError(ValueError):
    """A radio payload that is not a valid batch (truncated, bad varint, a sample out of bounds, bad extra)."""


@dataclass(frozen=True)
class Extra:
    """A message other than a sample, as its key, schema name and JSON payload."""

    key: str
    schema: str
    payload: bytes


@dataclass(frozen=True)
class Decoded:
    """A decoded batch: its sequence number, the samples (row by row, channels ascending) and the extras."""

    seq: int
    samples: list[RssiSample]
    extras: list[Extra]


# -- varints ------------------------------------------------------------------------------------------------------
def _put(out: bytearray, value: int) -> None:
    """Append `value` (any int of at most 64 bits signed) as a zigzag LEB128 varint."""
    z = (value << 1) ^ (value >> 63) if value < 0 else value << 1
    while z >= 0x80:
        out.append((z & 0x7F) | 0x80)
        z >>= 7
    out.append(z)


class _Reader:
    def __init__(self, data: bytes) -> None:
        self.data, self.i = data, 0

    def varint(self) -> int:
        z = shift = 0
        while True:
            if self.i >= len(self.data):
                raise RadioError("radio batch truncated")
            b = self.data[self.i]
            self.i += 1
            z |= (b & 0x7F) << shift
            if b < 0x80:
                break
            shift += 7
            if shift > 63:
                raise RadioError("radio batch: varint longer than 64 bits")
        return (z >> 1) ^ -(z & 1)

    def count(self, limit: int) -> int:
        n = self.varint()
        if not 0 <= n <= limit:
            raise RadioError(f"radio batch: count {n} outside 0..{limit}")
        return n

    def bytes(self) -> bytes:
        n = self.count(len(self.data) - self.i)
        self.i += n
        return self.data[self.i - n:self.i]

    def text(self) -> str:
        try:
            return self.bytes().decode()
        except UnicodeDecodeError as exc:
            raise RadioError(f"radio batch: bad UTF-8 ({exc.reason})") from None


# -- encoding -----------------------------------------------------------------------------------------------------
def _rows(samples: Iterable[RssiSample]) -> tuple[list[Row], list[dict[int, int]]]:
    """Scans of `samples`: the distinct (t_ns, position, attitude) rows in first-seen order, and per row channel ->
    centi-dBm. A second sample of one channel at an equal row (a repeated reading) gets a row of its own."""
    rows: list[Row] = []
    cells: list[dict[int, int]] = []
    where: dict[Row, list[int]] = {}
    for s in samples:
        row = (s.t_ns, s.lat, s.lon, s.alt_m, s.rel_alt_m, s.roll_deg, s.pitch_deg, s.yaw_deg)
        candidates = where.setdefault(row, [])
        i = next((j for j in candidates if s.channel not in cells[j]), None)
        if i is None:
            i = len(rows)
            rows.append(row)
            cells.append({})
            candidates.append(i)
        cells[i][s.channel] = round(s.rssi_dbm * CENTI)
    return rows, cells


def _quantised(row: Row) -> list[int]:
    return [row[0], round(row[1] * DEG_E7), round(row[2] * DEG_E7), round(row[3] * MM), round(row[4] * MM)]


def encode_batch(seq: int, samples: Iterable[RssiSample], extras: Iterable[Extra] = ()) -> bytes:
    """One batch of `samples` (one vehicle's, any channels, any order) and `extras`, as bytes."""
    rows, cells = _rows(samples)
    out = bytearray()
    for v in (FORMAT, seq, len(rows)):
        _put(out, v)
    prev = [0] * 5
    for row, rssi in zip(rows, cells, strict=True):
        q = _quantised(row)
        for a, b in zip(q, prev, strict=True):
            _put(out, a - b)
        prev = q
        attitude = row[5:]
        _put(out, sum(1 << k for k, angle in enumerate(attitude) if angle is not None))
        for angle in attitude:
            if angle is not None:
                _put(out, round(angle * CENTI))
        _put(out, sum(1 << ch for ch in rssi if ch < MASK_CHANNELS))
        others = sorted(ch for ch in rssi if ch >= MASK_CHANNELS)
        _put(out, len(others))
        for ch in others:
            _put(out, ch)
            _put(out, rssi[ch])
        for ch in sorted(ch for ch in rssi if ch < MASK_CHANNELS):
            _put(out, rssi[ch])
    extras = list(extras)
    _put(out, len(extras))
    for e in extras:
        for part in (e.key.encode(), e.schema.encode(), e.payload):
            _put(out, len(part))
            out += part
    return bytes(out)


# -- decoding -----------------------------------------------------------------------------------------------------
def _sample(vehicle: str, q: list[int], attitude: list[float | None], channel: int, centi_dbm: int) -> RssiSample:
    """The sample of one row and channel, validated as the bus validates a message."""
    from rssiloc.schemas.validation import encode

    s = RssiSample(t_ns=q[0], vehicle=vehicle, channel=channel, lat=q[1] / DEG_E7, lon=q[2] / DEG_E7,
                   alt_m=q[3] / MM, rel_alt_m=q[4] / MM, rssi_dbm=centi_dbm / CENTI,
                   roll_deg=attitude[0], pitch_deg=attitude[1], yaw_deg=attitude[2])
    try:
        encode(s)  # checks every bound (a Struct built in code is not validated)
    except MessageError as exc:
        raise RadioError(f"radio batch: {exc}") from None
    return s


def decode_batch(vehicle: str, payload: bytes) -> Decoded:
    """The samples and extras of one batch of `vehicle`; RadioError for anything that is not a valid batch (a bad
    sample or extra fails the whole batch: the sender never makes one)."""
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise RadioError(f"radio batch of {len(payload)} bytes, more than {MAX_PAYLOAD_BYTES}")
    r = _Reader(payload)
    version = r.varint()
    if version != FORMAT:
        raise RadioError(f"radio batch format {version}, this build reads {FORMAT}")
    seq = r.varint()
    if seq < 0:
        raise RadioError(f"radio batch: sequence number {seq}")
    samples: list[RssiSample] = []
    q = [0] * 5
    for _ in range(r.count(len(payload))):
        q = [a + r.varint() for a in q]
        flags = r.count(7)
        attitude = [r.varint() / CENTI if flags & (1 << k) else None for k in range(3)]
        mask = r.count((1 << MASK_CHANNELS) - 1)
        row: list[tuple[int, int]] = []
        for _ in range(r.count(256 - MASK_CHANNELS)):
            row.append((r.count(255), r.varint()))
        row += [(ch, r.varint()) for ch in range(MASK_CHANNELS) if mask & (1 << ch)]
        samples += [_sample(vehicle, q, attitude, ch, v) for ch, v in sorted(row)]
    extras = []
    for _ in range(r.count(len(payload))):
        key, schema, body = r.text(), r.text(), r.bytes()
        extras.append(Extra(key, schema, body))
    if r.i != len(payload):
        raise RadioError(f"radio batch: {len(payload) - r.i} bytes after the end")
    return Decoded(seq, samples, extras)


def check_extra(extra: Extra) -> None:
    """An extra's payload must be a valid message of its schema (MessageError otherwise)."""
    cls = BY_NAME.get(extra.schema)
    if cls is None:
        raise MessageError(f"radio extra: unknown schema {extra.schema!r}")
    decode(cls, extra.payload)


def sizes(samples: Sequence[RssiSample]) -> tuple[int, float]:
    """Bytes of the batch of `samples`, and bytes per sample."""
    n = len(encode_batch(0, samples))
    return n, n / max(1, len(samples))
