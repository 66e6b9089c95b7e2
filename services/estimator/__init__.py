"""The estimator: RSSI samples + calibration -> transmitter position estimates (pure numpy algorithms + services)."""
