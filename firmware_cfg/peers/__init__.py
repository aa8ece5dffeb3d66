"""Real firmware peers for tests: OctoPrint's VirtualPrinter in its own venv (``octoprint_python``).

OctoPrint pins ``psutil<7`` while this project's environment needs ``psutil>=7`` (IPython), so OctoPrint lives
in a venv of its own, ``<project venv>/peers/octoprint``, installed from ``octoprint-constraints.txt`` (every
package pinned, from a working install) by :func:`octoprint_python`; ``octoprint_bridge.py`` runs there and
serves the VirtualPrinter on a pseudo-terminal.
"""

from __future__ import annotations

import fcntl
import os
import subprocess
import sys
from pathlib import Path

OCTOPRINT_VERSION = "1.11.8"
HERE = Path(__file__).resolve().parent
BRIDGE = HERE / "octoprint_bridge.py"
CONSTRAINTS = HERE / "octoprint-constraints.txt"


def peer_venv(name: str = "octoprint") -> Path:
    """Where a peer's venv lives: inside the running venv (``make clean`` removes it with the project venv)."""
    return Path(sys.prefix) / "peers" / name


def octoprint_python(install: bool = True, timeout_s: float = 900.0) -> Path:
    """The Python of the OctoPrint venv; created (pinned, from PyPI) on first use when ``install``.

    Concurrent callers (pytest-xdist workers) wait on a lock file while one of them installs.
    Raises RuntimeError with pip's output when the install fails.
    """
    venv = peer_venv()
    python = venv / "bin" / "python"
    stamp = venv / f".octoprint-{OCTOPRINT_VERSION}"
    if stamp.exists():
        return python
    if not install:
        raise RuntimeError(f"OctoPrint {OCTOPRINT_VERSION} is not installed in {venv}")
    venv.parent.mkdir(parents=True, exist_ok=True)
    with open(venv.parent / ".octoprint.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if stamp.exists():
            return python
        steps = [[sys.executable, "-m", "venv", str(venv)],
                 [str(python), "-m", "pip", "install", "-q", "--disable-pip-version-check", "-c", str(CONSTRAINTS),
                  f"octoprint=={OCTOPRINT_VERSION}"]]
        env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
        for step in steps:
            proc = subprocess.run(step, capture_output=True, text=True, timeout=timeout_s, env=env)
            if proc.returncode != 0:
                raise RuntimeError(f"installing OctoPrint failed: {' '.join(step)}\n{proc.stdout}\n{proc.stderr}")
        stamp.touch()
    return python
