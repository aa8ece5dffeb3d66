"""``python -m liquifab`` is the ``liquifab`` command."""

from liquifab.cli import main

if __name__ == "__main__":
    main()
