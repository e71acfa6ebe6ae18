"""Progress lines on stderr for commands that take more than a second or two.

A `Progress` prints `<label>: i/N <what>  <elapsed> s` after a step once the command has
run for `after` seconds, then at most every `every` seconds, and always the last step, so
a quick command stays silent and a long one shows that it is alive and how far it is.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO

AFTER = 1.0  # s, silent below this (a command that ends sooner prints nothing)
EVERY = 1.0  # s, at most one line per this interval (the last step always prints)


class Progress:
    """Throttled progress of `total` steps on `stream` (default stderr)."""

    def __init__(
        self,
        label: str,
        total: int,
        stream: TextIO | None = None,
        after: float = AFTER,
        every: float = EVERY,
    ) -> None:
        self.label = label
        self.total = total
        self.stream = stream if stream is not None else sys.stderr
        self.after = after
        self.every = every
        self.start = time.perf_counter()
        self._last: float | None = None
        self.done = 0

    def step(self, what: str = "") -> None:
        """One step finished; `what` names it (e.g. 'circle v 0.5 m/s, delta 0.1 rad')."""
        self.done += 1
        now = time.perf_counter()
        elapsed = now - self.start
        due = elapsed >= self.after and (self._last is None or now - self._last >= self.every)
        if due or (self.done == self.total and self._last is not None):
            self._last = now
            detail = f" {what}" if what else ""
            self.stream.write(f"{self.label}: {self.done}/{self.total}{detail}  {elapsed:.1f} s\n")
            self.stream.flush()
