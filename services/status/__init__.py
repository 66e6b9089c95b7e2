"""`rssiloc status`: which rssiloc services are alive on the bus, and their newest counters."""
