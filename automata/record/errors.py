"""What can go wrong with a recording, and whose fault it was."""

from __future__ import annotations


class RecordError(Exception):
    """Base of every error the recorder and the reader raise."""


class UnknownTopicError(RecordError, KeyError):
    """A topic that is not in the recording schema (a caller's bug, raised at once)."""

    def __str__(self) -> str:  # KeyError would quote the whole message
        return str(self.args[0]) if self.args else "unknown topic"


class MessageTypeError(RecordError, TypeError):
    """A message whose type does not match its topic's schema."""


class RecordWriteError(RecordError, OSError):
    """The recording file could not be created or written (disk full, permissions)."""


class RecordReadError(RecordError, OSError):
    """A file that is not a recording at all (missing, unreadable, not MCAP)."""


class DecodeError(RecordError, ValueError):
    """A message payload that does not decode to its topic's type."""
