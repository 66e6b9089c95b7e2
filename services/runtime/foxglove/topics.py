"""The Foxglove topics rssiloc derives from its messages, in recordings (the recorder) and live (`rssiloc view`).

Topic names: `position`, `track`, `estimate`, `region95`, `stats`, `loiter`, `truth`, `plan`; `is_map_topic`.
Rationale and rules: docs/ARCHITECTURE.md, "Module notes".
"""

from __future__ import annotations

PREFIX = "/map/"


def position(vehicle: str) -> str:
    return f"{PREFIX}{vehicle}/position"


def track(vehicle: str) -> str:
    return f"{PREFIX}{vehicle}/track"


def estimate(vehicle: str, channel: int, site: str, method: str) -> str:
    return f"{PREFIX}{vehicle}/estimate/{channel}/{site}/{method}"


def region95(vehicle: str, channel: int, site: str, method: str) -> str:
    return estimate(vehicle, channel, site, method) + "/region95"


def stats(vehicle: str, channel: int, site: str, method: str) -> str:
    return estimate(vehicle, channel, site, method) + "/stats"


def loiter(vehicle: str) -> str:
    return f"{PREFIX}{vehicle}/loiter"


def truth(vehicle: str) -> str:
    return f"{PREFIX}{vehicle}/truth"


def plan(vehicle: str) -> str:
    return f"{PREFIX}{vehicle}/plan"


FENCE = f"{PREFIX}fence"


def is_map_topic(topic: str) -> bool:
    """A topic of this table (not an rssiloc key)."""
    return topic.startswith(PREFIX)
