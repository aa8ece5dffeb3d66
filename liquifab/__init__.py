"""LiquiFab CAD front door: project files, the ``liquifab`` command, the stage registry, atomic outputs.

    >>> from liquifab.project import load_project      # doctest: +SKIP
    >>> project = load_project("examples/reference-brick.toml")  # doctest: +SKIP
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("liquifab")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"
