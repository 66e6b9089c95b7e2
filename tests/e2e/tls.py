"""Test certificates for Zenoh over mutual TLS, made with the `openssl` CLI into a temporary directory.

A private CA signs one certificate per host: the ground station's (CN `gcs`, SAN IP of its radio address, so the
aircraft can verify the name it dials) and one per vehicle (CN = the vehicle id, which the ground router's access
control matches with `cert_common_names`). Keys are EC P-256 (small handshakes: they cross a 57600 bit/s radio) and
are written 0600. A second, unrelated CA ("rogue") signs a certificate that must be refused.

Nothing here is ever committed: every file is made by the test, in its own tmp dir (see deploy/README.md for how
keys are handled on a real aircraft and ground station). The json5 configs are rendered from deploy/tls/*.template
by substituting `${NAME}` placeholders (string.Template), so the files in deploy/ stay the single source.
"""

from __future__ import annotations

import os
import string
import subprocess
from dataclasses import dataclass
from pathlib import Path

TEMPLATES = Path(__file__).resolve().parents[2] / "deploy" / "tls"
DAYS = 2  # test certificates live for the test only; a short validity makes a leaked one worthless
# both usages on every leaf: a router is the TLS server of the links it accepts and the client of those it opens
LEAF_EXT = ("basicConstraints=critical,CA:FALSE\nkeyUsage=critical,digitalSignature,keyEncipherment\n"
            "extendedKeyUsage=serverAuth,clientAuth\nsubjectAltName={san}\n")
CA_EXT = "basicConstraints=critical,CA:TRUE\nkeyUsage=critical,keyCertSign,cRLSign\n"


@dataclass(frozen=True)
class Identity:
    """A certificate and its private key (PEM files)."""

    cert: Path
    key: Path


def _openssl(*args: str) -> None:
    res = subprocess.run(["openssl", *args], capture_output=True, text=True, timeout=30)
    if res.returncode != 0:
        raise RuntimeError(f"openssl {' '.join(args)} failed: {res.stderr.strip()}")


def _new_key(path: Path) -> None:
    _openssl("genpkey", "-algorithm", "EC", "-pkeyopt", "ec_paramgen_curve:P-256", "-out", str(path))
    os.chmod(path, 0o600)


def make_ca(directory: Path, name: str) -> Identity:
    """A self-signed CA `name` in `directory` (name.pem, name.key)."""
    directory.mkdir(parents=True, exist_ok=True)
    ca = Identity(directory / f"{name}.pem", directory / f"{name}.key")
    _new_key(ca.key)
    ext = directory / f"{name}.ext"
    ext.write_text(CA_EXT)
    _openssl("req", "-new", "-x509", "-key", str(ca.key), "-out", str(ca.cert), "-days", str(DAYS),
             "-subj", f"/O=rssiloc test/CN={name}", "-sha256", "-extensions", "v3_ca_rl",
             "-config", str(_req_config(directory, ext, "v3_ca_rl")))
    return ca


def _req_config(directory: Path, ext: Path, section: str) -> Path:
    """A minimal openssl config holding `ext` as section `section` (openssl 3 `req -x509` reads extensions so)."""
    conf = directory / f"{ext.stem}.cnf"
    conf.write_text(f"[req]\ndistinguished_name=dn\n[dn]\n[{section}]\n{ext.read_text()}")
    return conf


def issue(ca: Identity, directory: Path, common_name: str, san: str) -> Identity:
    """A leaf certificate for `common_name` signed by `ca`; `san` e.g. "IP:10.77.0.2" or "DNS:v1"."""
    leaf = Identity(directory / f"{common_name}.pem", directory / f"{common_name}.key")
    _new_key(leaf.key)
    csr = directory / f"{common_name}.csr"
    _openssl("req", "-new", "-key", str(leaf.key), "-out", str(csr), "-subj", f"/O=rssiloc test/CN={common_name}")
    ext = directory / f"{common_name}.ext"
    ext.write_text(LEAF_EXT.format(san=san))
    _openssl("x509", "-req", "-in", str(csr), "-CA", str(ca.cert), "-CAkey", str(ca.key), "-CAcreateserial",
             "-out", str(leaf.cert), "-days", str(DAYS), "-sha256", "-extfile", str(ext))
    csr.unlink()
    return leaf


@dataclass(frozen=True)
class Pki:
    """The test's PKI: the fleet CA, the gcs and vehicle identities, and a rogue CA's identity for the stranger."""

    ca: Identity
    gcs: Identity
    vehicles: dict[str, Identity]
    rogue: Identity


def make_pki(directory: Path, gcs_san: str, vehicles: tuple[str, ...] = ("v1",)) -> Pki:
    ca = make_ca(directory / "ca", "rssiloc-ca")
    hosts = directory / "hosts"
    hosts.mkdir(parents=True, exist_ok=True)
    gcs = issue(ca, hosts, "gcs", gcs_san)
    vehicle_ids = {v: issue(ca, hosts, v, f"DNS:{v}") for v in vehicles}
    rogue_ca = make_ca(directory / "rogue", "rogue-ca")
    # the stranger claims to be v1: only the signature (not the name) can tell it apart
    rogue = issue(rogue_ca, directory / "rogue", "v1", "DNS:v1")
    return Pki(ca, gcs, vehicle_ids, rogue)


def render(template: str, out: Path, **values: str | Path) -> Path:
    """deploy/tls/<template> with `${NAME}` placeholders filled in, written to `out`."""
    text = string.Template((TEMPLATES / template).read_text()).substitute({k: str(v) for k, v in values.items()})
    out.write_text(text)
    return out


def probe(endpoint: str, ca: Path | None, identity: Identity | None, key: str, timeout_ms: int) -> int:
    """Open a client session of `endpoint` (TLS with the given CA and identity, if any) and put one message on
    `key`. Returns 0 when the session opened and the put was sent, PROBE_REFUSED when no session could be opened."""
    import json

    import zenoh

    conf = zenoh.Config()
    tls: dict[str, object] = {}
    if ca is not None:
        tls["root_ca_certificate"] = str(ca)
    if identity is not None:
        tls.update(connect_private_key=str(identity.key), connect_certificate=str(identity.cert), enable_mtls=True)
    for k, v in {"mode": "client", "connect/endpoints": [endpoint], "scouting/multicast/enabled": False,
                 "scouting/gossip/enabled": False, "connect/timeout_ms": {"client": timeout_ms},
                 "connect/exit_on_failure": {"client": True}, "transport/link/tls": tls}.items():
        conf.insert_json5(k, json.dumps(v))
    try:
        session = zenoh.open(conf)
    except Exception as exc:  # zenoh's ZError: the router refused us (or never answered)
        print(f"refused: {exc}")
        return PROBE_REFUSED
    try:
        session.put(key, b'{"probe": true}')
        # a round trip on the same link after the put: once it returns, the router has routed the put
        replies = list(session.liveliness().get("rssiloc/alive/**", timeout=5.0))
        print(f"admitted: put {key}; {len(replies)} liveliness replies")
    finally:
        session.close()
    return 0


PROBE_REFUSED = 3


def main(argv: list[str] | None = None) -> int:
    """`python -m tests.e2e.tls ENDPOINT KEY [--ca PEM] [--cert PEM --key-file KEY]`: the stranger's probe."""
    import argparse

    p = argparse.ArgumentParser(prog="python -m tests.e2e.tls", description=main.__doc__)
    p.add_argument("endpoint")
    p.add_argument("key")
    p.add_argument("--ca", type=Path)
    p.add_argument("--cert", type=Path)
    p.add_argument("--key-file", type=Path)
    p.add_argument("--timeout-ms", type=int, default=5000)
    a = p.parse_args(argv)
    ident = Identity(a.cert, a.key_file) if a.cert and a.key_file else None
    return probe(a.endpoint, a.ca, ident, a.key, a.timeout_ms)


if __name__ == "__main__":
    raise SystemExit(main())
