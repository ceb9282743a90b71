"""Log lines per second, bounded: a peer that sends the same bad thing a million times gets one line a period.

Why: a logging call per hostile datagram is a disk-filling and CPU-eating attack of its own.
Every place that logs about *input* asks :meth:`LogLimiter.allow` with a key (what, from whom);
the first occurrence of a key in a period is logged, the rest only counted (``suppressed``), and
the table of keys is bounded so that many distinct keys cannot grow memory either.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Hashable


class LogLimiter:
    """At most one line per key per ``period_s``, at most ``max_lines_per_s`` lines in all."""

    def __init__(self, period_s: float = 10.0, max_keys: int = 1024, max_lines_per_s: float = 20.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.period_s, self.max_keys, self.clock = period_s, max_keys, clock
        self.rate = max_lines_per_s
        self.suppressed = 0
        self.logged = 0
        self._last: dict[Hashable, float] = {}
        self._tokens = max_lines_per_s
        self._refilled = clock()

    def allow(self, key: Hashable) -> bool:
        now = self.clock()
        self._tokens = min(self.rate, self._tokens + (now - self._refilled) * self.rate)
        self._refilled = now
        last = self._last.get(key)
        if (last is not None and now - last < self.period_s) or self._tokens < 1.0:
            self.suppressed += 1
            return False
        if len(self._last) >= self.max_keys:
            self._last.clear()
        self._last[key] = now
        self._tokens -= 1.0
        self.logged += 1
        return True
