"""`rssiloc report`: an offline view of a flight — map, calibration, the paper's clusters, estimates, errors.

Not a service: it reads a recording (or CSV) and runs the estimator's engine as a library, so it is the one place
that imports another package's code (services.estimator), by design; no service imports it.
"""
