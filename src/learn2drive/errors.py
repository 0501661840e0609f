"""Typed exceptions. The library raises these; the CLI turns them into one clear line.

Every message names the file (or stream) and the place (line, packet, timestamp) where known, so a
user can go straight to the bad input.
"""

from __future__ import annotations


class Learn2DriveError(Exception):
    """Base of every error learn2drive raises on purpose."""


class DataFormatError(Learn2DriveError):
    """A file does not have the format its reader expects."""

    def __init__(self, path, what: str, *, where: str | None = None):
        self.path = str(path)
        self.where = where
        self.what = what
        place = f" ({where})" if where else ""
        super().__init__(f"{self.path}{place}: {what}")

    def __reduce__(self):
        # pickle (how Dask sends a worker's error to the client) would call __init__ with the one
        # formatted message; rebuild it from its parts instead, so the same error arrives
        return _rebuild_format_error, (type(self), self.path, self.what, self.where)


def _rebuild_format_error(cls, path, what, where):
    return cls(path, what, where=where)


class TimestampError(DataFormatError):
    """Timestamps are not strictly increasing (going back, or repeated), or not finite.

    ``repairable``: a time policy (sort, drop, spread) would repair it; the caller that offers one
    (``open_drive(time_option=...)``) says how."""

    def __init__(self, path, what: str, *, where: str | None = None, repairable: bool = False):
        super().__init__(path, what, where=where)
        self.repairable = repairable


class MissingStreamError(Learn2DriveError):
    """A stream or topic that was asked for is not in the log; the message lists what is."""


class UnknownMessageTypeError(Learn2DriveError):
    """A message type that no reader of learn2drive converts."""


class ParameterError(Learn2DriveError, ValueError):
    """A parameter is out of its valid range; raised before any work starts."""
