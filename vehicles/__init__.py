"""What both programs share, and only that: the MAVLink link layer (``vehicles.mavlink``), MAVLink's
microservices (``vehicles.protocols``: commands, mission, fence, telemetry rates), the vehicle clock
estimated from their streams, geodesy, how a command line ends and names a missing extra, and the pure core
in ``vehicles.core`` (quad-tree, targets, sensor, the shared config).  Imports neither program; what only the
GCS uses lives in ``gcs`` (``gcs.fleet``, ``gcs.onboard``), what only the emulator uses in ``sim_vehicles``."""
