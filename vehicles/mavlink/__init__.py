"""The MAVLink link layer both programs speak through: the GCS's endpoint (``link``) over UDP, serial and TCP
(``transports``, ``hostport``), each vehicle's route, the duplicates several links deliver (``dedup``),
signing, the fast decoder, the project dialect, and the counters and rate-limited logs that bound what a peer
can cost.  It knows MAVLink frames and addresses, not what a mission does with them."""
