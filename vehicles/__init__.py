"""What both programs share: the MAVLink link layer and its protocols (commands, fence, mission, parameters,
signing), the vehicles' state and clock as the GCS sees them, the adapters, frames and geodesy, and the
pure core in ``vehicles.core`` (quad-tree, targets, sensor, the shared config).  Imports neither program."""
