"""rssiloc in MAVProxy: `module load rssiloc` shows the estimates ingest sends back over MAVLink (the console line and
the ADS-B marker of services/ingest/gcs_report.py) in MAVProxy's console and as 95% circles on its map. Needs only
the MAVLink stream MAVProxy already has, no Zenoh: it works wherever the pilot's telemetry link reaches."""
