"""The fixator's one error type."""

from bricks.errors import LiquifabError


class FixatorError(LiquifabError):
    """The hardware cannot be made for this spec and configuration; ``str()`` starts with ``"fixator.<field>: "``."""
