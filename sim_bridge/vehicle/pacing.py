"""Sub-millisecond deadlines on asyncio for `usv-sim serve` realtime pacing.

asyncio's timers wake up to 1 ms late: epoll rounds its timeout up to whole
milliseconds. So a periodic callback is scheduled `TIMER_EARLY_S` before its deadline
and then sleeps the remaining fraction of a millisecond (`sleep_until`): the loop is
blocked for under `TIMER_EARLY_S` per period and no CPU is spun.
"""

from __future__ import annotations

import time
from collections.abc import Callable

TIMER_EARLY_S = 0.0015  # wake this early, then sleep to the deadline


def sleep_until(when: float, clock: Callable[[], float] = time.monotonic) -> None:
    """Block until `clock()` >= when (at most TIMER_EARLY_S when the timer was early)."""
    now = clock()
    if now < when:
        time.sleep(min(when - now, TIMER_EARLY_S))
