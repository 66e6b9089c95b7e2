"""Every service's Zenoh configuration as its own flags build it, for the tests of the network defaults: the
service modules with the arguments each needs, and a reader of one config key."""

from __future__ import annotations

import json
from typing import Any

# every command with zenoh flags, with the least it needs to parse
SERVICES: dict[str, list[str]] = {
    "rssiloc.services.runtime.bus.router": [],
    "rssiloc.services.ingest.__main__": [],
    "rssiloc.services.simulator.__main__": [],
    "rssiloc.services.estimator.__main__": ["--site", "gcs"],
    "rssiloc.services.estimator.calibrate": ["--channel", "0", "--p0", "-55", "--d0", "100", "--n", "2.2"],
    "rssiloc.services.recorder.__main__": ["--out", "x.mcap"],
    "rssiloc.services.recorder.replay": ["x.mcap"],
}


def get(conf: object, key: str) -> Any:
    return json.loads(conf.get_json(key))  # type: ignore[attr-defined]
