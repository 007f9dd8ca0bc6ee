"""Readers that match no writer although the ROS graph names one: made anew.

Under CPU load a DDS reader has been seen to stay unmatched for good while its writer reports
the match (one-sided discovery: ~1 run in 200 at load average 10-20, and a few clean-clone CI
runs; issue 17 item 4). Messages to such a reader are lost, so the run stalls or never starts.
The graph (``count_publishers``) says whether this participant has discovered a writer of the
topic; if it has and the reader still matched none after :data:`RENEW_AFTER_S`, the reader is
destroyed and created anew (same type, topic, callback, QoS), which makes the DDS pair it again
with every writer its participant knows -- at most :data:`RENEW_MAX` times per topic. A
reader with no writer in the graph is left alone (the writer may not exist yet), and so is a
reader that matched: nothing can be waiting on a reader that matched no writer, so nothing is
lost by renewing it.
"""
from __future__ import annotations

import time

RENEW_AFTER_S = 2.0     # unmatched this long while the graph names a writer: renewed
RENEW_MAX = 3           # renewals per topic (a writer with incompatible QoS never matches)
CHECK_PERIOD_S = 0.5    # the check's period (two rmw queries per reader)


def _publishers(node, sub) -> tuple[int, int]:
    """(matched writers, writers the graph names) of a reader; (0, 0) once destroyed."""
    try:
        return sub.get_publisher_count(), node.count_publishers(sub.topic_name)
    except Exception:   # noqa: BLE001 - destroyed meanwhile (another thread renewed it)
        return 0, 0


#: fault injection for the tests of the recovery (docs/RELIABILITY.md): ``TOPIC:MARKER`` makes
#: the first node to write TOPIC (while the file MARKER does not exist: it creates it) write it
#: under another name, so that no reader ever discovers its writer, as in a one-sided discovery
FAULT_HIDE_WRITER = "DCT_SIM_FAULT_HIDE_WRITER"


def fault_hidden(topic: str) -> str | None:
    """The name to write ``topic`` under instead, once (:data:`FAULT_HIDE_WRITER`), or None."""
    import os
    spec = os.environ.get(FAULT_HIDE_WRITER, "")
    hidden, _, marker = spec.partition(":")
    if hidden != topic or not marker:
        return None
    try:
        fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o600)
    except OSError:
        return None                     # done once (or the marker cannot be made): no fault
    os.close(fd)
    return topic + "_hidden_by_fault_injection"


def matched(sub) -> bool:
    """The reader matched a writer (False once destroyed: another thread renewed it)."""
    try:
        return sub.get_publisher_count() >= 1
    except Exception:   # noqa: BLE001
        return False


def undiscovered(node, readers) -> list[str]:
    """Topics whose reader matched no writer and whose writers the graph does not name either
    (this participant has not discovered any: a renewal cannot help, a new writer can)."""
    return [sub.topic_name for sub in readers if _publishers(node, sub) == (0, 0)]


def unmatched_note(node, readers) -> str:
    """One phrase for a heartbeat and a stall message: the readers that matched no writer
    ("" when every reader matched one)."""
    parts = []
    for sub in readers:
        matched, known = _publishers(node, sub)
        if matched < 1:
            parts.append(f"{sub.topic_name} (the graph names {known} writer"
                         f"{'' if known == 1 else 's'})")
    return ("readers that matched no writer: " + ", ".join(parts)) if parts else ""


class ReaderRenewal:
    """Finds the readers due to be made anew (:meth:`due`) and makes them (:meth:`renew`).
    Call both from the thread that spins the node."""

    def __init__(self, node, warn) -> None:
        self.node, self.warn = node, warn
        self._since: dict[str, float] = {}     # topic -> unmatched with a known writer since
        self.renewed: dict[str, int] = {}      # topic -> renewals so far
        self._checked = 0.0

    def due(self, readers, now: float | None = None) -> list:
        """The readers (rclpy subscriptions, or a function giving them: called only when a
        check is due) that matched no writer for RENEW_AFTER_S while the graph names one
        (checked every CHECK_PERIOD_S; [] in between)."""
        now = time.monotonic() if now is None else now
        if now - self._checked < CHECK_PERIOD_S:
            return []
        self._checked = now
        if callable(readers):
            readers = readers()
        out = []
        for sub in readers:
            topic = sub.topic_name
            matched, known = _publishers(self.node, sub)
            if matched >= 1 or known < 1:
                self._since.pop(topic, None)
                continue
            since = self._since.setdefault(topic, now)
            if now - since >= RENEW_AFTER_S and self.renewed.get(topic, 0) < RENEW_MAX:
                out.append(sub)
        return out

    def renew(self, sub, now: float | None = None):
        """A new subscription like ``sub`` (its type, topic, callback, QoS, raw mode and
        ``hot`` mark); ``sub`` is destroyed. Returns the new one."""
        now = time.monotonic() if now is None else now
        node, topic = self.node, sub.topic_name
        known = _publishers(node, sub)[1]
        new = node.create_subscription(sub.msg_type, sub.topic, sub.callback, sub.qos_profile,
                                       raw=sub.raw)
        if hasattr(sub, "hot"):
            new.hot = sub.hot
        node.destroy_subscription(sub)
        n = self.renewed[topic] = self.renewed.get(topic, 0) + 1
        waited = now - self._since.get(topic, now)
        self._since[topic] = now
        self.warn(f"the reader of {topic} matched no writer for {waited:.1f} s although the ROS "
                  f"graph names {known} writer{'' if known == 1 else 's'} of it: made anew ({n} of at most {RENEW_MAX}; a writer with "
                  f"incompatible QoS never matches)")
        return new
