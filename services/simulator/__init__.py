"""The simulator: a fixed-wing UAV, its GPS, the radio channel and the paper's RSSI sensor, sent as MAVLink.

`api.simulate()` is the pure core (arrays and a truth dict); `__main__` sends it as an ArduPlane would.
"""
