"""Sub-millisecond deadlines on asyncio for `usv-sim serve` realtime pacing.

asyncio's timers wake 0.5-2 ms late: epoll rounds its timeout up to whole
milliseconds, and the seconds-to-milliseconds conversion can add one more (measured:
a timer 8.5 ms ahead fires 1.7 ms late, one 9.75 ms ahead 0.5 ms late). So a periodic
callback is scheduled `TIMER_EARLY_S` before its deadline and then sleeps the rest
(`sleep_until`): the loop is blocked for under `TIMER_EARLY_S` per period and no CPU
is spun.
"""

from __future__ import annotations

import time
from collections.abc import Callable

TIMER_EARLY_S = 0.0025  # wake this early, then sleep to the deadline


def sleep_until(when: float, clock: Callable[[], float] = time.monotonic) -> None:
    """Block until `clock()` >= when (at most TIMER_EARLY_S when the timer was early)."""
    now = clock()
    if now < when:
        time.sleep(min(when - now, TIMER_EARLY_S))
