"""``python -m pipeline.fisheye {train,evaluate,estimate} ...`` (see :mod:`pipeline.cli.fisheye`)."""

from __future__ import annotations

import sys

if __name__ == "__main__":
    from pipeline.cli.fisheye import main

    sys.exit(main())
