"""rssiloc: locate stationary radio transmitters from the RSSI a single UAV measures, as Zenoh microservices.

One import name for the whole distribution: `rssiloc.schemas` (the contracts) and `rssiloc.services` (the services and
their shared runtime) are the checkout's top-level `schemas/` and `services/`, mapped under `rssiloc` at install
(pyproject's package-dir), so nothing generic lands in site-packages.
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("rssiloc")
except PackageNotFoundError:  # a checkout that was never installed
    __version__ = "0+unknown"

__all__ = ["__version__", "init"]


def init(mpstate: object) -> object:
    """MAVProxy's entry point: `module load rssiloc` (MAVProxy imports a module by its bare name and calls its init)
    gives services/mavproxy's module. Imported here, lazily: MAVProxy is only in a ground station's environment."""
    from rssiloc.services.mavproxy.module import RssilocModule

    return RssilocModule(mpstate)
