"""The error a run file raises: one line naming the file, the line (or row) and the channel."""

from __future__ import annotations

from ..errors import UserError


class RunFileError(UserError):
    """A run file that cannot be used as it is (exit code 2).

    ``RunFileError("runs/x.csv", "time goes backwards", line=213, channel="Engine RPM")`` reads
    ``runs/x.csv line 213, channel Engine RPM: time goes backwards``.
    """

    def __init__(self, file: str, message: str, *, line: int | None = None,
                 channel: str | None = None, where: str = "line"):
        self.file, self.line, self.channel, self.reason = str(file), line, channel, message
        self.where = where
        place = self.file
        if line is not None:
            place += f" {where} {line}"
        if channel is not None:
            place += f", channel {channel}"
        super().__init__(f"{place}: {message}")
