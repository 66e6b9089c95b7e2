"""rssiloc contracts: the messages exchanged over Zenoh, their JSON Schemas, the key registry and the MAVLink dialect.

Nothing here imports zenoh: these are plain data definitions that every service, test and outside tool shares.
"""
