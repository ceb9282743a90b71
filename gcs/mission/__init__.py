"""The live mission: orchestration of the shared pure core (planner, tracker, metrics) over MAVLink."""
