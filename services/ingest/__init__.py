"""ingest: MAVLink from the aircraft -> RssiSample and VehiclePosition on Zenoh, with every bad input counted.

Pure logic (framing, signing, clock, interpolation, validation, frame -> message) lives in plain modules with no Zenoh
import; `__main__` wires them to a MAVLink input and the bus.
"""
