"""The shared runtime every service uses: Zenoh config from CLI flags, a typed bus, liveliness, geometry, MAVLink."""
