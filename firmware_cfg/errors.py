"""Errors of the rig package."""

from bricks.errors import LiquifabError


class RigError(LiquifabError):
    """Bad rig input or an impossible program; the message names the field and the limit."""


class SenderError(LiquifabError):
    """The sender could not recover; the rig was stopped (M112). ``line`` is the program line number."""

    def __init__(self, message: str, line: int | None = None, report: object = None) -> None:
        super().__init__(message)
        self.line = line
        self.report = report
