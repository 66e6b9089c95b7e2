"""The planning thread's work: one step of the machine on the newest snapshot and what it publishes (the plan, the
sealed command), the `stale` plan when nothing arrives, and the service's status."""

from __future__ import annotations

import logging

from rssiloc import __version__
from rssiloc.schemas import keys
from rssiloc.schemas.messages import ServiceStatus
from rssiloc.services.planner.machine import Planner
from rssiloc.services.planner.seal import Seal
from rssiloc.services.planner.store import Store
from rssiloc.services.runtime.bus.zenoh_bus import Bus

log = logging.getLogger("rssiloc.planner")


def step(bus: Bus, machine: Planner, store: Store, last_state: str | None, seal: Seal | None = None) -> str | None:
    """One planning step on the newest snapshot; any exception is that step's counted loss, never the service's."""
    counters = bus.counters
    try:
        inputs, acks, resume = store.take()
        if inputs is None:
            return last_state
        if resume is not None and not store.published_plan:
            machine.resume(resume)
            log.info("resumed from the previous plan: state %s, found %s, %d commands", resume.state,
                     list(resume.found), resume.commands_sent)
        for ack in acks:
            machine.on_ack(ack)
        out = machine.step(inputs, store.guided_now)
    except Exception as exc:
        counters.reject("planning_error", f"{type(exc).__name__}: {exc}")
        log.debug("planning error", exc_info=True)
        return last_state
    try:
        bus.publish(keys.guidance_plan(machine.config.vehicle), out.plan)
        store.published_plan = True
        counters.add("plans_published")
        if out.command is not None:
            bus.publish(keys.guidance_command(machine.config.vehicle), seal(out.command) if seal else out.command)
            counters.add("commands_published")
            log.info("command %d: %.7f %.7f %.0f m, loiter %.0f m (channel %s)", out.command.seq, out.command.lat,
                     out.command.lon, out.command.rel_alt_m, out.command.loiter_radius_m, out.command.channel)
    except Exception as exc:
        counters.reject("publish_error", f"{type(exc).__name__}: {exc}")
        log.debug("publish error", exc_info=True)
    state = out.plan.state
    if state == "refused":  # counted and logged (the first few, then every 1000th) besides the plan's own count
        counters.reject("unsafe_path", out.plan.reason or "")
    if state != last_state:
        log_fn = log.warning if state in ("stale", "refused") else log.info
        log_fn("plan %s%s", state, f": {out.plan.reason}" if out.plan.reason else "")
    return state


def publish_stale(bus: Bus, machine: Planner, store: Store, reason: str) -> None:
    try:
        with store.lock:
            now = store.latest.now_ns
        plan = machine.stale_plan(now, reason)
        bus.publish(keys.guidance_plan(machine.config.vehicle), plan)
        store.published_plan = True
        bus.counters.add("plans_published")
    except Exception as exc:
        bus.counters.reject("publish_error", f"{type(exc).__name__}: {exc}")


def publish_status(bus: Bus, machine: Planner, store: Store, instance: str) -> None:
    v = machine.config.vehicle
    snap = bus.counters.snapshot()
    snap.update(machine.counts)
    snap["commands_sent"] = machine.commands_sent
    snap["waypoints_refused"] = machine.refused
    snap["ignored_estimate_methods"] = store.ignored_methods
    snap["steps_skipped"] = store.skipped
    snap["wild_timestamps"] = store.clock.refused  # refused by the source clock (runtime/bus/source_clock.py)
    with store.lock:
        now = store.latest.now_ns
    try:
        bus.publish(keys.status(v, "planner"), ServiceStatus(now, v, "planner", instance, snap, __version__))
    except Exception:  # a status is news, not a reason to stop planning
        bus.counters.add("status_errors")
        log.exception("status not published")

