"""The shared pure core: quad-tree, world (targets), sensor, randomness and the shared config schema.

Both the ground station (``gcs``) and the emulator (``sim_vehicles``) import it; it imports neither,
and knows nothing of time, sockets or asyncio (``tests/unit/test_import_rule.py`` checks this).
"""
