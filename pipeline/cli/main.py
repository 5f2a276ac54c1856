"""``python -m pipeline {train,evaluate,estimate} --estimator fisheye|selfocc ...``.

Each estimator brings its own options; ``python -m pipeline train --estimator fisheye -h``
lists them. Estimator B (``fisheye``, paper B) is :mod:`pipeline.fisheye`; estimator A
(``selfocc``, paper A) is :mod:`pipeline.selfocc`. Without ``--checkpoint`` both use the
shipped models (:mod:`pipeline.common.models`).
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

ESTIMATORS = {"fisheye": "pipeline.cli.fisheye", "selfocc": "pipeline.cli.selfocc"}
COMMANDS = ("train", "evaluate", "estimate")


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    pre = argparse.ArgumentParser(prog="python -m pipeline", add_help=False)
    pre.add_argument("command", choices=COMMANDS)
    pre.add_argument("--estimator", choices=sorted(ESTIMATORS), required=True)
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__.strip())
        return 0
    known, rest = pre.parse_known_args(argv)
    try:
        cli = importlib.import_module(ESTIMATORS[known.estimator])
    except ModuleNotFoundError as exc:
        if exc.name and exc.name.startswith(ESTIMATORS[known.estimator].rsplit(".", 1)[0]):
            print(f"error: estimator {known.estimator!r} is not available yet in this version", file=sys.stderr)
            return 2
        raise
    parser = argparse.ArgumentParser(prog=f"python -m pipeline {known.command} --estimator {known.estimator}")
    getattr(cli, f"add_{known.command}_arguments")(parser)
    args = parser.parse_args(rest)
    return int(getattr(cli, f"run_{known.command}")(args))


if __name__ == "__main__":
    sys.exit(main())
