"""At most N log lines per second from each bridge logger; the rest counted, never written.

Whoever can reach the broker or the map's port decides how often the bridges log (every refused
command, every 401 is a line): without a bound, a flood of them fills the disk of the GCS that is
flying the fleet.  :class:`RateLimit` is a :class:`logging.Filter` with a token bucket per logger:
``per_second`` lines on average, bursts up to ``burst``; what it holds back is counted in
:attr:`suppressed` and announced by the next line that passes ("... 1234 lines suppressed").
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

BRIDGE_LOGGERS = (
    "gcs.commands",
    "gcs.livemap",
    "gcs.mqtt",
    "gcs.mqtt.client",
    "gcs.feed",
    "aiohttp.server",
    "aiohttp.web",
)


@dataclass(eq=False)
class RateLimit(logging.Filter):
    per_second: float = 10.0
    burst: float = 20.0
    clock: Callable[[], float] = time.monotonic
    suppressed: int = 0
    _tokens: float = field(default=-1.0, repr=False)
    _last: float = field(default=0.0, repr=False)
    _held: int = field(default=0, repr=False)

    def __post_init__(self) -> None:
        super().__init__()

    def filter(self, record: logging.LogRecord) -> bool:
        now = self.clock()
        if self._tokens < 0:
            self._tokens, self._last = self.burst, now
        self._tokens = min(self.burst, self._tokens + (now - self._last) * self.per_second)
        self._last = now
        if self._tokens < 1.0:
            self.suppressed += 1
            self._held += 1
            return False
        self._tokens -= 1.0
        if self._held:
            record.msg = (
                f"{record.getMessage()} ({self._held} earlier lines suppressed by the log rate limit)"
            )
            record.args = None
            self._held = 0
        return True


def install(per_second: float, names: Iterable[str] = BRIDGE_LOGGERS) -> dict[str, RateLimit]:
    """Put one :class:`RateLimit` on each named logger (replacing an earlier one); returns them."""
    limits = {}
    for name in names:
        logger = logging.getLogger(name)
        for old in [f for f in logger.filters if isinstance(f, RateLimit)]:
            logger.removeFilter(old)
        limits[name] = RateLimit(per_second, max(2 * per_second, 5.0))
        logger.addFilter(limits[name])
    return limits
