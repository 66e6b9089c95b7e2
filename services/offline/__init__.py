"""Offline tools: `rssiloc estimate` and `rssiloc report` over recorded files (CSV, MCAP, tlog).

They are not services: nothing runs them on the bus and no service imports them. They compose the services' pure
logic as libraries — ingest's MAVLink decoding to read a tlog exactly as the live ingest would, the estimator's
engine to estimate exactly as the live estimator does — so a file gives what a live run on it would have given.
"""
