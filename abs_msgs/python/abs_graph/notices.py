"""Count every event of a kind, report each kind once: the nodes' rule for bad or odd input.

Pure Python (no rclpy): the cores keep a :class:`NoticeCounter` and their node shells log what
:meth:`NoticeCounter.take` returns, so a burst of bad samples costs one log line and a count.
"""

from __future__ import annotations

from collections import Counter


class NoticeCounter:
    """Counts of events by kind, with the first notice of each kind queued for the log.

    Attributes:
        counts: occurrences by kind (a ``collections.Counter``; 0 for a kind never seen).
    """

    #: Appended to a kind's first notice, so the log says why the next ones are missing.
    ONCE_SUFFIX = " (logged once; every occurrence is counted)"

    def __init__(self):
        self.counts: Counter[str] = Counter()
        self._reported: set[str] = set()
        self._pending: list[str] = []

    def notice(self, kind: str, text: str) -> bool:
        """Count one ``kind`` event; queue ``text`` if it is the kind's first. True if it was."""
        self.counts[kind] += 1
        if kind in self._reported:
            return False
        self._reported.add(kind)
        self._pending.append(text + self.ONCE_SUFFIX)
        return True

    def take(self) -> list[str]:
        """The queued first notices, oldest first; the queue is emptied."""
        pending, self._pending = self._pending, []
        return pending
