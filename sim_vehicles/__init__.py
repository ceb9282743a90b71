"""The bundled emulator: vehicles that speak MAVLink like PX4, ArduPilot or a generic autopilot over UDP, the
world of moving targets they fly over with its truth log, and the companion camera (``sim_vehicles camera``)
that gives any vehicle detections.  It imports ``vehicles``, never ``gcs``."""
