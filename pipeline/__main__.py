"""``python -m pipeline {train,evaluate,estimate} --estimator fisheye|selfocc ...`` (see :mod:`pipeline.cli.main`)."""

from __future__ import annotations

import sys

from pipeline.cli.main import main

if __name__ == "__main__":
    sys.exit(main())
