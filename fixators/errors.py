"""The fixator's one error type."""


class FixatorError(ValueError):
    """The hardware cannot be made for this spec and configuration; ``str()`` starts with ``"fixator.<field>: "``."""
