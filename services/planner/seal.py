"""The planner's seal on each command the machine makes: this process's source and, with --command-key, the
command's HMAC-SHA256 tag (ingest takes commands from this planner only)."""

from __future__ import annotations

import secrets
from dataclasses import dataclass

import msgspec

from rssiloc.schemas.messages import GuidanceCommand
from rssiloc.services.runtime.fleet import command_auth

MAX_ID = 64  # schemas.messages.ID_PATTERN: a key chunk of 1-64 characters


def command_source(instance: str) -> str:
    """This process's `source` on its commands: the instance and a random suffix, so a planner restarted under the
    same --instance (and without the bus's plan history to resume its sequence from) starts a sequence of its own
    instead of being refused as a replay of its predecessor's."""
    return f"{instance[:MAX_ID - 7]}-{secrets.token_hex(3)}"


@dataclass(frozen=True)
class Seal:
    """What the service adds to each command the machine makes: its source (this planner's instance: ingest keeps a
    sequence per source, so a restarted planner is a new one) and, with --command-key, its HMAC-SHA256 tag."""

    source: str
    key: bytes | None = None

    def __call__(self, cmd: GuidanceCommand) -> GuidanceCommand:
        cmd = msgspec.structs.replace(cmd, source=self.source)
        return command_auth.sign(cmd, self.key) if self.key is not None else cmd
