"""The key registry: every Zenoh key expression rssiloc uses, in one place.

Ids go in the path, versions never do. Every id is one key chunk (`ID_PATTERN`): no '/', no wildcards. Each row
(`KeySpec`) also carries the key's delivery policy, which the Bus applies (services/runtime/bus/zenoh_bus.py): plain or
advanced publisher, cache depth, history and recovery for late joiners, recovered by the recorder, answered to a plain
`get`, expected rate. `markdown_table()` renders the rows for the README.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from rssiloc.schemas.messages import (
    ID_PATTERN,
    AutopilotState,
    Calibration,
    Estimate,
    GuidanceAck,
    GuidanceCommand,
    GuidancePlan,
    RssiSample,
    ServiceStatus,
    SimTruth,
    VehiclePosition,
)

ROOT = "rssiloc"
ALL = f"{ROOT}/**"  # the recorder's default: covers every key below (proved by a contract test)
ALIVE_PREFIX = f"{ROOT}/alive"

_ID = re.compile(ID_PATTERN)


RESERVED_VEHICLE_IDS = frozenset({"alive"})  # rssiloc/alive/** holds liveliness tokens


def _id(value: str, what: str) -> str:
    if not isinstance(value, str) or not _ID.fullmatch(value):
        raise ValueError(f"invalid {what} id {value!r}: use 1-64 of A-Z a-z 0-9 _ -")
    if what == "vehicle" and value in RESERVED_VEHICLE_IDS:
        raise ValueError(f"vehicle id {value!r} is reserved")
    return value


def _channel(value: int) -> str:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 255:
        raise ValueError(f"invalid channel {value!r}: an integer 0..255")
    return str(value)


def rssi(vehicle: str, channel: int) -> str:
    return f"{ROOT}/{_id(vehicle, 'vehicle')}/rssi/{_channel(channel)}"


def position(vehicle: str) -> str:
    return f"{ROOT}/{_id(vehicle, 'vehicle')}/position"


def calibration(vehicle: str, channel: int) -> str:
    return f"{ROOT}/{_id(vehicle, 'vehicle')}/calibration/{_channel(channel)}"


def estimate(vehicle: str, channel: int, site: str) -> str:
    return f"{ROOT}/{_id(vehicle, 'vehicle')}/estimate/{_channel(channel)}/{_id(site, 'site')}"


def status(vehicle: str, service: str) -> str:
    return f"{ROOT}/{_id(vehicle, 'vehicle')}/status/{_id(service, 'service')}"


def truth(vehicle: str) -> str:
    return f"{ROOT}/{_id(vehicle, 'vehicle')}/truth"


def autopilot(vehicle: str) -> str:
    return f"{ROOT}/{_id(vehicle, 'vehicle')}/autopilot"


def guidance_plan(vehicle: str) -> str:
    return f"{ROOT}/{_id(vehicle, 'vehicle')}/guidance/plan"


def guidance_command(vehicle: str) -> str:
    return f"{ROOT}/{_id(vehicle, 'vehicle')}/guidance/command"


def guidance_ack(vehicle: str) -> str:
    return f"{ROOT}/{_id(vehicle, 'vehicle')}/guidance/ack"


def radio_live(vehicle: str) -> str:
    return f"{ROOT}/{_id(vehicle, 'vehicle')}/radio/live"


def radio_history(vehicle: str) -> str:
    return f"{ROOT}/{_id(vehicle, 'vehicle')}/radio/history"


def alive(service: str, instance: str) -> str:
    return f"{ALIVE_PREFIX}/{_id(service, 'service')}/{_id(instance, 'instance')}"


def rssi_all(vehicle: str = "*") -> str:
    return f"{ROOT}/{vehicle}/rssi/*"


def calibration_all(vehicle: str = "*") -> str:
    return f"{ROOT}/{vehicle}/calibration/*"


def estimate_all(vehicle: str = "*", site: str = "*") -> str:
    return f"{ROOT}/{vehicle}/estimate/*/{site}"


def status_all(vehicle: str = "*") -> str:
    return f"{ROOT}/{vehicle}/status/*"


def alive_all() -> str:
    return f"{ALIVE_PREFIX}/**"


PLAIN = "plain"  # a zenoh Publisher: live only
ADVANCED = "advanced"  # a zenoh.ext AdvancedPublisher: a cache for late joiners, sequence numbers for miss detection
LIVELINESS = "liveliness"  # a liveliness token, not a publication


@dataclass(frozen=True)
class KeySpec:
    """One row of the registry: a key template, the message on it, who publishes it, and how it is delivered.

    delivery  PLAIN, ADVANCED or LIVELINESS (what the Bus declares for a key of this row).
    cache     samples an AdvancedPublisher keeps per key for late joiners and gap recovery (0 when PLAIN); ingest's
              `--cache` overrides the rssi depth.
    history   a subscriber (Bus.subscribe) asks the publishers' caches for what was published before it joined.
    recovered a subscriber also recovers samples it missed (heartbeat miss detection, retransmission from the
              cache); the recorder records this row through such a subscriber by default.
    on_get    the publishing Bus answers a plain zenoh `get` on the key with the latest payload it published.
    rate      the expected rate, for a human sizing a link.
    """

    name: str
    template: str
    message: type | None
    publisher: str
    delivery: str = PLAIN
    cache: int = 0
    history: bool = False
    recovered: bool = False
    on_get: bool = False
    rate: str = ""

    @property
    def advanced(self) -> bool:
        return self.delivery == ADVANCED

    @property
    def pattern(self) -> str:
        """The template with every id a `*`: the key expression of every key of this row."""
        return re.sub(r"\{\w+\}", "*", self.template)


RSSI_CACHE = 3600  # an hour of 1 Hz scans per channel: a restarted estimator recovers the whole flight so far

REGISTRY: tuple[KeySpec, ...] = (
    KeySpec("rssi", f"{ROOT}/{{vehicle}}/rssi/{{channel}}", RssiSample, "ingest",
            ADVANCED, RSSI_CACHE, history=True, recovered=True, rate="1 Hz per channel (one RSSI_SCAN a second)"),
    # positions at map rate are not recovered: after an outage they would double what must cross the radio
    KeySpec("position", f"{ROOT}/{{vehicle}}/position", VehiclePosition, "ingest",
            PLAIN, on_get=True, rate="<= 5 Hz (ingest --position-rate-hz)"),
    KeySpec("calibration", f"{ROOT}/{{vehicle}}/calibration/{{channel}}", Calibration, "estimator or operator",
            ADVANCED, 1, history=True, recovered=True, on_get=True, rate="once per flight (first loiter) or by hand"),
    KeySpec("estimate", f"{ROOT}/{{vehicle}}/estimate/{{channel}}/{{site}}", Estimate, "estimator",
            ADVANCED, 1, history=True, on_get=True, rate="every --every samples (50) per channel and method"),
    KeySpec("status", f"{ROOT}/{{vehicle}}/status/{{service}}", ServiceStatus, "every service",
            ADVANCED, 1, history=True, on_get=True, rate="1 Hz (ingest, recorder), 0.2 Hz (estimator)"),
    KeySpec("truth", f"{ROOT}/{{vehicle}}/truth", SimTruth, "simulator",
            ADVANCED, 1, history=True, recovered=True, on_get=True, rate="once per simulated flight"),
    KeySpec("autopilot", f"{ROOT}/{{vehicle}}/autopilot", AutopilotState, "ingest",
            PLAIN, on_get=True, rate="1 Hz (each autopilot HEARTBEAT)"),
    KeySpec("plan", f"{ROOT}/{{vehicle}}/guidance/plan", GuidancePlan, "planner",
            ADVANCED, 1, history=True, on_get=True, rate="1 Hz (each planning step)"),
    # commands are never replayed to a late joiner: a stale go-to must not reach an autopilot
    KeySpec("command", f"{ROOT}/{{vehicle}}/guidance/command", GuidanceCommand, "planner (--engage)",
            PLAIN, on_get=True, rate="<= 0.5 Hz (planner --min-command-interval-s 2)"),
    KeySpec("ack", f"{ROOT}/{{vehicle}}/guidance/ack", GuidanceAck, "ingest (--accept-commands)",
            PLAIN, on_get=True, rate="one per command"),
    # the relay's hop over the radio (services/relay): binary batches of samples (codec.py), not JSON messages
    KeySpec("radio", f"{ROOT}/{{vehicle}}/radio/live", None, "relay --role onboard",
            PLAIN, rate="one batch per scan (1 Hz), all channels"),
    KeySpec("radio-history", f"{ROOT}/{{vehicle}}/radio/history", None, "relay --role onboard (queryable)",
            PLAIN, rate="the GCS relay's catch-up: chunks paced to --history-share of the link"),
    KeySpec("alive", f"{ALIVE_PREFIX}/{{service}}/{{instance}}", None, "every service (liveliness token)",
            LIVELINESS, rate="one token per running service"),
)
BY_NAME = {spec.name: spec for spec in REGISTRY}


def markdown_table() -> str:
    """The registry as the README's markdown table: key, message, publisher, delivery, cache, recovered, get, rate."""
    def delivery(spec: KeySpec) -> str:
        late = "history + recovery" if spec.recovered else "history" if spec.history else "live only"
        return f"{spec.delivery} ({late})" if spec.delivery != LIVELINESS else spec.delivery

    lines = ["| key | message | publisher | delivery | cache | recovered | latest on `get` | rate |",
             "|---|---|---|---|---|---|---|---|"]
    for spec in REGISTRY:
        lines.append(f"| `{spec.template}` | {spec.message.__name__ if spec.message else '-'} | {spec.publisher} | "
                     f"{delivery(spec)} | {spec.cache or '-'} | {'yes' if spec.recovered else 'no'} | "
                     f"{'yes' if spec.on_get else 'no'} | {spec.rate} |")
    return "\n".join(lines)
RECOVERED: tuple[str, ...] = tuple(spec.pattern for spec in REGISTRY if spec.recovered)  # the recorder's default


_PARSERS: tuple[tuple[re.Pattern[str], KeySpec], ...] = tuple(
    (re.compile("^" + re.sub(r"\\\{(\w+)\\\}", r"(?P<\1>[^/]+)", re.escape(spec.template)) + "$"), spec)
    for spec in REGISTRY
)


def parse(key: str) -> tuple[KeySpec, dict[str, str]]:
    """Which registry entry a concrete key belongs to, and its ids; ValueError for a key outside the registry."""
    for pattern, spec in _PARSERS:
        m = pattern.match(key)
        if m:
            return spec, m.groupdict()
    raise ValueError(f"key {key!r} is not in the rssiloc registry")


def spec_for(key_expr: str) -> KeySpec | None:
    """The registry row a key or key expression belongs to: the row of a concrete key (`parse`), else the one row
    whose pattern includes the expression (`rssiloc/*/rssi/*`, `rssiloc/v1/calibration/*`); None for an expression
    that spans several rows (`rssiloc/**`) or none."""
    if "*" not in key_expr and "$" not in key_expr:
        try:
            return parse(key_expr)[0]
        except ValueError:
            return None
    chunks = key_expr.split("/")
    rows = [spec for spec in REGISTRY if _includes(spec.pattern.split("/"), chunks)]
    return rows[0] if len(rows) == 1 else None


def _includes(pattern: list[str], chunks: list[str]) -> bool:
    """Whether a pattern of literal and `*` chunks includes the expression `chunks` (chunk for chunk, `*` including
    any one chunk, `*` or `a$*`; a `**` is included by nothing: it may span rows).
    Pure string logic: schemas/ imports no zenoh."""
    if len(pattern) != len(chunks):
        return False
    for p, c in zip(pattern, chunks, strict=True):
        if p == "*":
            if c == "**":  # the one wildcard that spans chunks
                return False
        elif p != c:  # a literal chunk, or a `$*` sub-chunk wildcard that may be anything
            return False
    return True
