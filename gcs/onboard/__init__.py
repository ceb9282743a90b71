"""What the GCS puts on board every vehicle before take-off, and reads back: the limits of the mission's
policy (``limits``: fence, ceiling, failsafes), the failsafe parameters by firmware version
(``failsafe_params``), and the fence by ArduPilot's legacy FENCE_POINT protocol where the mission protocol
carries none (``fence_legacy``)."""
