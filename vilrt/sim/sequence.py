"""Sequence windows of the simulation link: which sequence numbers of one sender stream (one
``(session_id, message type)``) a receiver accepts, so that no single datagram can move the
stream where the real sender's messages no longer fit.

Rule (vilrt choice, issue 16):
- the first message of a stream anchors it;
- a sequence in ``(anchor, anchor + window]`` is accepted and becomes the anchor (gaps are lost
  datagrams; a late 10 Hz state is worse than none, so nothing older is taken);
- anything else is dropped: ``OLD`` (a duplicate or reordered message, or a replay) or ``JUMP``
  (beyond the window: a forged or corrupted number), and the anchor does not move;
- a run of ``resync_run`` consecutive dropped messages, each within ``window`` after the one
  before, re-anchors the stream on the last of them (which is accepted): the sender really
  jumped (a loss longer than the window) or a forged in-window number moved the anchor ahead of
  the real sender.  Runs behind the anchor re-anchor only on unauthenticated links: with a shared
  key nobody can forge an in-window number, and a backward run could only be a replay.

A message accepted in the window ends any run.  The endpoint checks the datagram's origin (peer
address and session) before it offers a sequence here, so a run is always from the stream's own
peer.  With ``window = 20`` and ``resync_run = 3`` at 10 Hz, a loss of up to 2 s is absorbed
and a resynchronisation costs three messages (0.3 s).
"""

from __future__ import annotations

import enum

SEQUENCE_WINDOW = 20  # messages: a 2 s loss at 10 Hz still fits
RESYNC_RUN = 3  # consecutive consistent out-of-window messages that re-anchor a stream


class SequenceVerdict(enum.Enum):
    ACCEPTED = "accepted"  # in the window (or the stream's first message)
    RESYNCED = "resynced"  # accepted: it completed a run that re-anchored the stream
    OLD = "old"  # at or behind the anchor: dropped
    JUMP = "jump"  # beyond the window: dropped


class SequenceWindow:
    """The acceptance state of one sender stream."""

    __slots__ = ("window", "resync_run", "backward_resync", "anchor", "_run_last", "_run_length")

    def __init__(self, window: int = SEQUENCE_WINDOW, resync_run: int = RESYNC_RUN,
                 backward_resync: bool = True) -> None:
        self.window = window
        self.resync_run = resync_run
        self.backward_resync = backward_resync
        self.anchor: int | None = None
        self._run_last = 0
        self._run_length = 0

    def offer(self, sequence: int) -> SequenceVerdict:
        """Judge ``sequence`` and update the anchor (see the module rule)."""
        if self.anchor is None or self.anchor < sequence <= self.anchor + self.window:
            self.anchor = sequence
            self._run_length = 0
            return SequenceVerdict.ACCEPTED
        verdict = SequenceVerdict.OLD if sequence <= self.anchor else SequenceVerdict.JUMP
        if verdict is SequenceVerdict.OLD and not self.backward_resync:
            return verdict
        if self._run_length and self._run_last < sequence <= self._run_last + self.window:
            self._run_length += 1
        else:
            self._run_length = 1
        self._run_last = sequence
        if self._run_length < self.resync_run:
            return verdict
        self.anchor = sequence
        self._run_length = 0
        return SequenceVerdict.RESYNCED
