"""The recorder's writing of one queued message: into the MCAP file, with the map messages derived from it (and
the fence with the first); a message that cannot be recorded is counted, never an error of the recording."""

from __future__ import annotations

import struct

from rssiloc.schemas.validation import MessageError
from rssiloc.services.recorder.intake import Item
from rssiloc.services.recorder.mcap_sink import McapSink, RecordRejected
from rssiloc.services.runtime.bus.counters import Counters
from rssiloc.services.runtime.foxglove.feed import map_input
from rssiloc.services.runtime.foxglove.map import MapTopics


class Writer:
    """Writes each message into `sink` and, unless `maps` is None, the map messages derived from it."""

    def __init__(self, sink: McapSink, maps: MapTopics | None, counters: Counters) -> None:
        self.sink = sink
        self.maps = maps
        self.counters = counters
        self.fence_pending = maps is not None and maps.fence is not None

    def write(self, item: Item) -> None:
        """One message; an OSError (the file) is raised, anything else about this message is counted."""
        try:
            self.sink.write(*item)
            self.counters.add("recorded")
            if self.maps is not None:
                self.fence_pending = record_map(self.sink, self.maps, item, self.fence_pending, self.counters)
        except RecordRejected as exc:
            self.counters.reject(exc.reason, str(exc))
        except OSError:
            raise
        except Exception as exc:  # never seen; still one message lost, not the recording
            self.counters.reject("write_failed", f"{item[0]!r}: {type(exc).__name__}: {exc}")


def record_map(sink: McapSink, maps: MapTopics, item: Item, fence_pending: bool, counters: Counters) -> bool:
    """Write the map messages derived from one recorded sample (and the fence, with the first): a sample the map
    cannot use (`map_skipped_bad_message`) or a map message that cannot be written (`rejected_map_<reason>`) is
    counted, never an error of the recording. Returns whether the fence is still to be written."""
    key, encoding, payload, log_time = item
    try:
        fence = maps.fence_message(log_time) if fence_pending else None
        if fence is not None:
            sink.write_map(fence, log_time)
            fence_pending = False
        msg = map_input(key, encoding, payload)
        for out in maps.on_message(msg) if msg is not None else []:
            sink.write_map(out, log_time)
            counters.add("recorded_map")
    except MessageError:
        counters.add("map_skipped_bad_message")
    except RecordRejected as exc:
        counters.reject(f"map_{exc.reason}", str(exc))
    except (ValueError, TypeError, OverflowError, struct.error) as exc:  # never seen: a map message, not the file
        counters.reject("map_unrecordable", f"{key}: {type(exc).__name__}: {exc}")
    return fence_pending
