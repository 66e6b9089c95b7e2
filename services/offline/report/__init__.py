"""`rssiloc report`: an offline view of a flight — map, calibration, the paper's clusters, estimates, errors."""
