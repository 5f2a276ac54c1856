"""``python -m pipeline.fisheye {train,evaluate,estimate} ...`` (see :mod:`pipeline.fisheye.cli`)."""

from __future__ import annotations

import sys

from pipeline.fisheye.cli import main

if __name__ == "__main__":
    sys.exit(main())
