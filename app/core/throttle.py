"""Login throttling: exponential back-off per account and per address.

Each key (``account:<name>``, ``address:<ip>``) counts its failed logins in a row. The first
``free_failures`` cost nothing; each later one locks the key for ``base_s * 2**k`` seconds
(k = 0, 1, 2, ...; at most ``max_lock_s``). A locked key is answered 429 before any password
is hashed. A successful login clears its account's count. The table holds at most
``max_keys`` keys (the oldest are forgotten first), so a flood of names cannot grow it.

>>> t = LoginThrottle(free_failures=1, base_s=2.0, clock=lambda: 0.0)
>>> t.failed(["account:ada"]); t.retry_after(["account:ada"])
0.0
>>> t.failed(["account:ada"]); t.retry_after(["account:ada"])
2.0
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Iterable
from dataclasses import dataclass

__all__ = ["LoginThrottle"]


@dataclass
class _Entry:
    failures: int = 0
    locked_until: float = 0.0


class LoginThrottle:
    """Thread-safe counts of failed logins, for one server process."""

    def __init__(
        self,
        *,
        free_failures: int = 5,
        base_s: float = 1.0,
        max_lock_s: float = 900.0,
        max_keys: int = 100_000,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if free_failures < 0 or base_s <= 0 or max_lock_s < base_s or max_keys < 1:
            raise ValueError(
                "need free_failures >= 0, 0 < base_s <= max_lock_s and max_keys >= 1, got "
                f"{free_failures!r}, {base_s!r}, {max_lock_s!r}, {max_keys!r}"
            )
        self.free_failures = free_failures
        self.base_s = base_s
        self.max_lock_s = max_lock_s
        self.max_keys = max_keys
        self._clock = clock
        self._entries: OrderedDict[str, _Entry] = OrderedDict()
        self._lock = threading.Lock()

    def retry_after(self, keys: Iterable[str]) -> float:
        """Seconds until every key of ``keys`` may try again (0: now)."""
        now = self._clock()
        with self._lock:
            waits = [e.locked_until - now for k in keys if (e := self._entries.get(k))]
        return max([0.0, *waits])

    def failed(self, keys: Iterable[str]) -> None:
        """Count one failed login against each key."""
        now = self._clock()
        with self._lock:
            for key in keys:
                entry = self._entries.pop(key, None) or _Entry()
                entry.failures += 1
                over = entry.failures - self.free_failures
                if over > 0:
                    lock_s = min(self.base_s * 2.0 ** min(over - 1, 60), self.max_lock_s)
                    entry.locked_until = now + lock_s
                self._entries[key] = entry
            while len(self._entries) > self.max_keys:
                self._entries.popitem(last=False)

    def succeeded(self, keys: Iterable[str]) -> None:
        """Forget the failures of ``keys``."""
        with self._lock:
            for key in keys:
                self._entries.pop(key, None)
