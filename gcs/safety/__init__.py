"""The safety layer: the mission proposes setpoints, this layer disposes.

Pure functions of measured states and proposed points (numpy in, decisions out; no I/O, no time,
no asyncio), so they can be property-tested on their own:

* :mod:`gcs.safety.geometry` -- distances between points and straight-line legs;
* :mod:`gcs.safety.envelope` -- the fence box and the ceiling, and the *stack clamp* that moves
  every layer together instead of merging them onto one altitude;
* :mod:`gcs.safety.layer` -- :func:`guard`, which every setpoint of the GCS passes through;
* :mod:`gcs.safety.monitor` -- the runtime separation monitor on measured positions.
"""

from gcs.safety.envelope import Envelope, stack_clamp
from gcs.safety.geometry import leg_distances, segment_distance
from gcs.safety.layer import Guarded, guard
from gcs.safety.monitor import SeparationMonitor

__all__ = [
    "Envelope",
    "Guarded",
    "SeparationMonitor",
    "guard",
    "leg_distances",
    "segment_distance",
    "stack_clamp",
]
