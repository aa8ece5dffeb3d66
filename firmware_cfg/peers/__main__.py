"""``python -m firmware_cfg.peers``: install the pinned test peers (OctoPrint's VirtualPrinter in its own venv)."""

from firmware_cfg.peers import octoprint_python

if __name__ == "__main__":
    print(f"OctoPrint peer ready: {octoprint_python()}")
