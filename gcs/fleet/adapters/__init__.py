"""Vehicle adapters: one interface (``base.Vehicle``), one implementation per way of talking to an autopilot."""
