"""Cut a real flight log down to what a track needs, record by record, as tests/data keeps it (tests/data/README.md).

    .venv/bin/python scripts/excerpt_flight_log.py IN.BIN OUT.bin      # DataFlash: FMT/FMTU/UNIT/MULT/MSG, GPS,
                                                                       # every 2nd POS and ATT
    .venv/bin/python scripts/excerpt_flight_log.py IN.ulg OUT.ulg TOPIC,TOPIC,...   # ULog: every definition and
                                                                       # subscription, the named topics' data

Each kept record is copied byte for byte, so DFReader and pyulog read the excerpt's records exactly as the original's.
"""

from __future__ import annotations

import struct
import sys
from pathlib import Path

DF_HEAD = b"\xa3\x95"
DF_FMT = 128  # the FMT record's type id; its length is fixed
DF_FMT_LEN = 89
DF_KEEP = {"FMT", "FMTU", "UNIT", "MULT", "MSG", "GPS", "POS", "ATT"}
DF_STRIDE = {"POS": 2, "ATT": 2}
ULOG_HEADER = 16
ULOG_DROPPED = "LCSO"  # logged strings, tagged strings, sync, dropouts: a track needs none of them


def dataflash(data: bytes) -> bytes:
    lengths, names, seen = {DF_FMT: DF_FMT_LEN}, {DF_FMT: "FMT"}, dict[str, int]()
    out, i = bytearray(), 0
    while i + 3 <= len(data):
        n = lengths.get(data[i + 2]) if data[i:i + 2] == DF_HEAD else None
        if n is None:  # not at a record: resynchronise a byte later, as DFReader does
            i += 1
            continue
        rec = data[i:i + n]
        if data[i + 2] == DF_FMT:
            lengths[rec[3]], names[rec[3]] = rec[4], rec[5:9].rstrip(b"\0").decode()
        name = names[data[i + 2]]
        k = seen[name] = seen.get(name, -1) + 1
        if name in DF_KEEP and k % DF_STRIDE.get(name, 1) == 0:
            out += rec
        i += n
    return bytes(out)


def ulog(data: bytes, topics: set[str]) -> bytes:
    out, i, ids = bytearray(data[:ULOG_HEADER]), ULOG_HEADER, set()
    while i + 3 <= len(data):
        size, kind = struct.unpack_from("<HB", data, i)
        rec = data[i:i + 3 + size]
        if len(rec) < 3 + size:
            break
        if chr(kind) == "A" and rec[6:].decode(errors="replace") in topics:
            ids.add(struct.unpack_from("<H", rec, 4)[0])
        if chr(kind) == "D":
            if struct.unpack_from("<H", rec, 3)[0] in ids:
                out += rec
        elif chr(kind) not in ULOG_DROPPED:
            out += rec
        i += 3 + size
    return bytes(out)


def main(argv: list[str]) -> int:
    if len(argv) not in (2, 3):
        print(__doc__, file=sys.stderr)
        return 2
    src, dst = Path(argv[0]), Path(argv[1])
    data = src.read_bytes()
    cut = ulog(data, set(argv[2].split(","))) if src.suffix.lower() == ".ulg" else dataflash(data)
    with open(dst, "xb") as fh:  # never over an existing file
        fh.write(cut)
    print(f"{src}: {len(data):,} -> {len(cut):,} bytes")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
