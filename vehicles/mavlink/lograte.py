"""Log lines per second, bounded: a peer that sends the same bad thing a million times gets one line a period.

Why: a logging call per hostile datagram is a disk-filling and CPU-eating attack of its own.
Every place that logs about *input* asks :meth:`LogLimiter.allow` with a key (what, from whom);
the first occurrence of a key in a period is logged, the rest only counted (``suppressed``), and
the table of keys is bounded so that many distinct keys cannot grow memory either.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Hashable
from typing import ClassVar


class LogLimiter:
    """At most one line per key per ``period_s``, at most ``max_lines_per_s`` lines in all."""

    def __init__(
        self,
        period_s: float = 10.0,
        max_keys: int = 1024,
        max_lines_per_s: float = 20.0,
        clock: Callable[[], float] = time.monotonic,
        burst: int = 1,
    ) -> None:
        self.period_s, self.max_keys, self.clock, self.burst = period_s, max_keys, clock, burst
        self.rate = max_lines_per_s
        self.suppressed = 0
        self.logged = 0
        self._last: dict[Hashable, tuple[float, int]] = {}  # key -> (window start, lines in it)
        self._tokens = max_lines_per_s
        self._refilled = clock()

    def allow(self, key: Hashable) -> bool:
        now = self.clock()
        self._tokens = min(self.rate, self._tokens + (now - self._refilled) * self.rate)
        self._refilled = now
        start, count = self._last.get(key, (now, 0))
        if now - start >= self.period_s:
            start, count = now, 0
        if count >= self.burst or self._tokens < 1.0:
            self.suppressed += 1
            return False
        if len(self._last) >= self.max_keys and key not in self._last:
            self._last.clear()
        self._last[key] = (start, count + 1)
        self._tokens -= 1.0
        self.logged += 1
        return True


class RateLimitFilter(logging.Filter):
    """A handler filter: at most ``burst`` lines per (logger, message template, first int argument -- usually a
    sysid) per period, and at most ``max_lines_per_s`` in all.  Installed on ``gcs serve``'s log handlers, so
    no sender can flood the log whatever code path it finds; :func:`suppressed_total` is the counter.
    """

    instances: ClassVar[list[RateLimitFilter]] = []

    def __init__(self, period_s: float = 10.0, burst: int = 10, max_lines_per_s: float = 50.0) -> None:
        super().__init__()
        self.limiter = LogLimiter(period_s, max_keys=4096, max_lines_per_s=max_lines_per_s, burst=burst)
        RateLimitFilter.instances.append(self)

    def filter(self, record: logging.LogRecord) -> bool:
        args = record.args if isinstance(record.args, tuple) else ()
        first = args[0] if args and isinstance(args[0], int) else None
        return self.limiter.allow((record.name, str(record.msg), first))


def suppressed_total() -> int:
    """Log lines held back by every :class:`RateLimitFilter` of this process."""
    return sum(f.limiter.suppressed for f in RateLimitFilter.instances)
