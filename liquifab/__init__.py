"""LiquiFab CAD front door: project files, the ``liquifab`` command, the stage registry, atomic outputs, and the
same in Python (:mod:`liquifab.api`).

    >>> import liquifab                                       # doctest: +SKIP
    >>> job = liquifab.load("examples/reference-brick.toml")  # doctest: +SKIP
    >>> job.solve()["brick"].area, job.plan().steps[0].ports  # doctest: +SKIP
    >>> job.write("out/ref")                                  # doctest: +SKIP
"""

from typing import Any


def __getattr__(name: str) -> Any:
    # the version is read from the installed metadata on first use: importlib.metadata costs ~40 ms of start-up
    if name == "__version__":
        from importlib.metadata import PackageNotFoundError, version

        try:
            value = version("liquifab")
        except PackageNotFoundError:  # running from a source tree that is not installed
            value = "0.0.0+unknown"
        globals()["__version__"] = value
        return value
    raise AttributeError(f"module 'liquifab' has no attribute {name!r}")


def load(path, console=None):
    """Read a project file and return its :class:`liquifab.api.Job` (``check``, ``solve``, ``plan``, ``fixators``,
    ``write``)."""
    from liquifab.api import load as _load

    return _load(path, console=console)


__all__ = ["__version__", "load"]
