"""Starting Ray in tests on a busy machine: Ray gives a starting raylet 30 s (hard-coded) to
register, which a heavily loaded 2-core machine can miss; a few tries ride that out."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")
TRIES = 3


def with_retries(start: Callable[[], T], cleanup: Callable[[], None]) -> T:
    """``start()``, retried after ``cleanup()`` when Ray's node start-up times out."""
    for attempt in range(1, TRIES + 1):
        try:
            return start()
        except Exception as error:  # noqa: BLE001  (Ray raises a bare Exception for this)
            if "timed out during startup" not in str(error) or attempt == TRIES:
                raise
            cleanup()
            time.sleep(2)
    raise AssertionError("unreachable")
