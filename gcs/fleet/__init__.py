"""The GCS's view of its vehicles: each one's state as heard (``state``, every field screened by ``inbound``),
the battery it believes, the guided speeds it flies at, the frames its setpoints are sent in, and the adapter
(pymavlink or MAVSDK) that commands it.  The emulator's own vehicles are ``sim_vehicles``; this is what a
ground station knows of any vehicle, real or emulated, from the link alone."""
