"""Rate-limited logging of a high-volume topic: count everything, write a sample.

A flood of invalid packets (``/net/rejected``) must not fill an agent's log and its writer
queue: :class:`SampledTopic` writes at most ``max_per_s`` records per second of log time (a
token bucket) and counts the rest.  Get one with :meth:`rpbc_dist.logs.writer.McapLog.sampled`::

    rejected = log.sampled("/net/rejected", max_per_s=50)
    rejected.log_bytes(raw, t_recv_ns, fields={"key": key, "reason": reason})
    ...
    summary["rejected_logged"] = rejected.counts()   # seen / written / skipped
"""

from __future__ import annotations

import threading
from collections.abc import Mapping
from typing import Any

__all__ = ["SampledTopic"]


class SampledTopic:
    """Rate-limited logging of one high-volume topic of a :class:`~rpbc_dist.logs.writer.McapLog`.

    Every call is counted; at most ``max_per_s`` records per second of *log time* (bursts of up
    to ``burst`` records, default ``max(1, max_per_s)``: a token bucket) are written, the others
    are only counted.  Each written record gets two extra fields: ``sample_seen`` (calls so far,
    this one included) and ``sample_skipped`` (calls not written since the previous written
    record).  :meth:`counts` gives the totals (e.g. for an end-of-run summary).  Thread-safe.

    Args:
        log: the file to write to.
        topic: the topic.
        max_per_s: records written per second of log time (> 0).
        burst: records that may be written at once after a quiet period (≥ 1).
    """

    def __init__(self, log: Any, topic: str, max_per_s: float, burst: int | None = None) -> None:
        if not max_per_s > 0:
            raise ValueError("max_per_s must be > 0")
        self.log_file = log
        self.topic = topic
        self.max_per_s = float(max_per_s)
        self.burst = max(1, int(burst if burst is not None else max(1.0, max_per_s)))
        self._lock = threading.Lock()
        self._tokens = float(self.burst)
        self._t_last: int | None = None
        self.seen = 0
        self.written = 0
        self._skipped_since = 0

    def _admit(self, t_ns: int) -> tuple[bool, int, int]:
        """Count one call at log time ``t_ns``; (write it?, seen, skipped since last write)."""
        with self._lock:
            self.seen += 1
            if self._t_last is not None and t_ns > self._t_last:
                self._tokens = min(
                    float(self.burst), self._tokens + (t_ns - self._t_last) * 1e-9 * self.max_per_s
                )
            if self._t_last is None or t_ns > self._t_last:
                self._t_last = t_ns
            if self._tokens < 1.0:
                self._skipped_since += 1
                return False, self.seen, 0
            self._tokens -= 1.0
            skipped, self._skipped_since = self._skipped_since, 0
            self.written += 1
            return True, self.seen, skipped

    def log(
        self,
        obj: Mapping[str, Any],
        log_time_ns: int,
        publish_time_ns: int | None = None,
        sequence: int = 0,
    ) -> bool:
        """Count one record and write it if the rate allows; ``True`` if it was queued."""
        ok, seen, skipped = self._admit(log_time_ns)
        if not ok:
            return False
        rec = {**obj, "sample_seen": seen, "sample_skipped": skipped}
        return self.log_file.log(self.topic, rec, log_time_ns, publish_time_ns, sequence)

    def log_bytes(
        self,
        data: bytes | bytearray | memoryview,
        log_time_ns: int,
        publish_time_ns: int | None = None,
        sequence: int = 0,
        fields: Mapping[str, Any] | None = None,
    ) -> bool:
        """Like ``McapLog.log_bytes``, rate-limited; ``True`` if it was queued."""
        ok, seen, skipped = self._admit(log_time_ns)
        if not ok:
            return False
        extra = {**(fields or {}), "sample_seen": seen, "sample_skipped": skipped}
        return self.log_file.log_bytes(
            self.topic, data, log_time_ns, publish_time_ns, sequence, fields=extra
        )

    def counts(self) -> dict[str, int]:
        """``{"seen": calls, "written": records queued, "skipped": calls not written}``."""
        with self._lock:
            return {"seen": self.seen, "written": self.written, "skipped": self.seen - self.written}
