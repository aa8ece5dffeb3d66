"""Errors of the rig package."""


class RigError(ValueError):
    """Bad rig input or an impossible program; the message names the field and the limit."""


class SenderError(RuntimeError):
    """The sender could not recover; the rig was stopped (M112). ``line`` is the program line number."""

    def __init__(self, message: str, line: int | None = None, report: object = None) -> None:
        super().__init__(message)
        self.line = line
        self.report = report
