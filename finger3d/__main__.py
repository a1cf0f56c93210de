"""``python -m finger3d``: the same as the ``finger3d`` command (``finger3d.cli.main``)."""
import sys

from finger3d.cli import main

if __name__ == "__main__":
    sys.exit(main())
