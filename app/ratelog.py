"""Logging a peer can trigger, rate-limited: one line per reason per interval, with a count.

A datagram from anyone can make the server want to log (a failure, a refusal). Each such line goes
through :class:`PeerLog` under a reason (a fixed string of the code, never the peer's data): the
first of a reason in an interval is logged, the others are counted and the next line of that
reason says how many were left out.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

#: One line per reason per this many seconds.
LOG_INTERVAL_S = 10.0
#: The most reasons tracked (they are the code's own strings: a bound, not an eviction rule).
MAX_REASONS = 256


class Throttle:
    """At most one pass per reason per ``interval_s``; the passes say how many were held back."""

    def __init__(self, interval_s: float = LOG_INTERVAL_S,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self._interval_s = interval_s
        self._clock = clock
        #: Per reason: when it last passed, and how many were held back since.
        self._last: dict[str, list[float]] = {}

    @property
    def interval_s(self) -> float:
        return self._interval_s

    def allow(self, reason: str) -> int | None:
        """None while ``reason`` passed within the interval (counted), else how many were held
        back since it last passed."""
        now_s = self._clock()
        last = self._last.get(reason)
        if last is not None and now_s - last[0] < self._interval_s:
            last[1] += 1
            return None
        if last is None and len(self._last) >= MAX_REASONS:
            self._last.clear()
        self._last[reason] = [now_s, 0]
        return int(last[1]) if last is not None else 0


class PeerLog:
    """A logger's lines, each under a reason, at most one per reason per ``interval_s``."""

    def __init__(self, logger: logging.Logger, interval_s: float = LOG_INTERVAL_S,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self._logger = logger
        self._throttle = Throttle(interval_s, clock)

    def log(self, level: int, reason: str, message: str, *args: object, exc_info: bool = False) -> bool:
        """Log ``message % args`` under ``reason`` unless one of it was logged within the
        interval (then only count it); whether it was logged."""
        if not self._logger.isEnabledFor(level):
            return False
        suppressed = self._throttle.allow(reason)
        if suppressed is None:
            return False
        if suppressed:
            message += " (and %d more of these in the last %.0f s)"
            args = (*args, suppressed, self._throttle.interval_s)
        self._logger.log(level, message, *args, exc_info=exc_info)
        return True

    def debug(self, reason: str, message: str, *args: object) -> bool:
        return self.log(logging.DEBUG, reason, message, *args)

    def warning(self, reason: str, message: str, *args: object) -> bool:
        return self.log(logging.WARNING, reason, message, *args)

    def exception(self, reason: str, message: str, *args: object) -> bool:
        """An error line with the traceback of the exception being handled."""
        return self.log(logging.ERROR, reason, message, *args, exc_info=True)
