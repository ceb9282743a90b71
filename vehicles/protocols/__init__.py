"""MAVLink's microservices, as both ends use them: commands and their ACKs (``commands``, with waits that
keep the caller's cancel: ``deadlines``), one request and its awaited answer (``exchange``), the mission
protocol and the fence carried on it, and the telemetry rates a ground station asks for."""
