"""Issue 24 item 2: only the planner may command. The HMAC-SHA256 authenticator covers every field of the command
(a change to any one fails), ingest's gate refuses an unsigned, wrongly keyed or tampered command and a signed
replay, and the planner's Seal stamps its source and signs with its key."""

from __future__ import annotations

import hashlib

import msgspec
import pytest

from rssiloc.schemas.messages import GuidanceCommand
from rssiloc.schemas.validation import decode, encode
from rssiloc.services.ingest.gate import Envelope, Gate
from rssiloc.services.planner.seal import Seal, command_source
from rssiloc.services.runtime.fleet import command_auth
from rssiloc.services.runtime.geo.fence import parse_fence
from tests.support.fences import box

KEY = hashlib.sha256(b"issue 24 command key").digest()
OTHER = hashlib.sha256(b"a second planner's key").digest()
S = 1_000_000_000
T0 = 1_700_000_000 * S
LAT0, LON0 = 40.8, 29.36
HERE = (T0, LAT0, LON0)


def cmd(seq: int = 1, **kw: object) -> GuidanceCommand:
    c = GuidanceCommand(T0, "v1", seq, LAT0 + 0.001, LON0, 40.0, 0.0, 8.0, 0, "planner-1")
    return msgspec.structs.replace(c, **kw)


def keyed_gate() -> Gate:
    return Gate(Envelope(parse_fence(box(LAT0, LON0, 500.0)), 20.0, 100.0), key=KEY)


def test_the_tag_is_hex_and_survives_the_wire() -> None:
    signed = command_auth.sign(cmd(), KEY)
    assert signed.auth is not None and len(signed.auth) == 64 and int(signed.auth, 16) >= 0
    received = decode(GuidanceCommand, encode(signed))  # what ingest decodes is what the planner signed
    assert command_auth.verify(received, KEY) and not command_auth.verify(received, OTHER)


@pytest.mark.parametrize("change", [dict(t_ns=T0 + 1), dict(vehicle="v2"), dict(seq=2), dict(lat=LAT0 + 0.002),
                                    dict(lon=LON0 + 1e-7), dict(rel_alt_m=41.0), dict(loiter_radius_m=1.0),
                                    dict(speed_mps=None), dict(channel=1), dict(source="planner-2")])
def test_a_change_to_any_field_breaks_the_tag(change: dict[str, object]) -> None:
    signed = command_auth.sign(cmd(), KEY)
    assert command_auth.verify(signed, KEY)
    assert not command_auth.verify(msgspec.structs.replace(signed, **change), KEY)


def test_the_keyed_gate_takes_only_the_planners_commands() -> None:
    g = keyed_gate()

    def why(c: GuidanceCommand) -> str | None:
        r = g.admit(c, T0) or g.check(c, HERE, T0, False)
        return None if r is None else r.reason

    assert why(cmd(1)) == "unsigned"  # a stray session on the bus
    assert why(command_auth.sign(cmd(2), OTHER)) == "bad_auth"  # a misconfigured second planner
    assert why(msgspec.structs.replace(command_auth.sign(cmd(3), KEY), lat=LAT0 + 0.002)) == "bad_auth"  # tampered
    assert why(msgspec.structs.replace(cmd(4), auth="0" * 64)) == "bad_auth"
    good = command_auth.sign(cmd(5), KEY)
    assert why(good) is None
    assert why(good) == "replay"  # the planner's own command, recorded and sent again
    assert why(command_auth.sign(cmd(1, source="planner-2"), KEY)) is None  # a restarted planner: a new source


def test_an_unsigned_gate_takes_unsigned_commands() -> None:
    g = Gate(Envelope(parse_fence(box(LAT0, LON0, 500.0)), 20.0, 100.0))  # --insecure-commands
    assert g.admit(cmd(1), T0) is None and g.check(cmd(1), HERE, T0, False) is None


def test_the_planners_seal_sets_its_source_and_signs() -> None:
    bare = cmd(7, source=None)
    sealed = Seal("host-42", KEY)(bare)
    assert sealed.source == "host-42" and command_auth.verify(sealed, KEY)
    assert keyed_gate().admit(sealed, T0) is None
    unsigned = Seal("host-42")(bare)
    assert (unsigned.source, unsigned.auth) == ("host-42", None)


def test_each_planner_process_is_a_source_of_its_own() -> None:
    a, b = command_source("onboard"), command_source("onboard")  # one --instance, restarted
    assert a != b and a.startswith("onboard-")
    long = command_source("x" * 64)
    assert len(long) == 64 and msgspec.structs.replace(cmd(), source=long).source == long
    decode(GuidanceCommand, encode(cmd(source=long)))  # a valid Id
