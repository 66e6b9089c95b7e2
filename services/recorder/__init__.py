"""Recorder, replay and report: Zenoh keys into MCAP files and back."""
