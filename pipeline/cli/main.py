"""``python -m pipeline {train,evaluate,estimate} --estimator fisheye|selfocc ...``.

Each estimator brings its own options; ``python -m pipeline train --estimator fisheye -h``
lists them. Estimator B (``fisheye``, paper B) is :mod:`pipeline.fisheye`; estimator A
(``selfocc``, paper A) is :mod:`pipeline.selfocc`. Without ``--checkpoint`` both use the
shipped models (:mod:`pipeline.common.models`).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from types import ModuleType

ESTIMATORS = ("fisheye", "selfocc")
COMMANDS = ("train", "evaluate", "estimate")


def _estimator_cli(estimator: str) -> ModuleType:
    """The command-line module of ``estimator``, imported only when asked (each pulls in torch and its models)."""
    if estimator == "fisheye":
        from pipeline.cli import fisheye as cli
    else:
        from pipeline.cli import selfocc as cli
    return cli


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    pre = argparse.ArgumentParser(prog="python -m pipeline", add_help=False)
    pre.add_argument("command", choices=COMMANDS)
    pre.add_argument("--estimator", choices=sorted(ESTIMATORS), required=True)
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__.strip())
        return 0
    known, rest = pre.parse_known_args(argv)
    cli = _estimator_cli(known.estimator)
    parser = argparse.ArgumentParser(prog=f"python -m pipeline {known.command} --estimator {known.estimator}")
    getattr(cli, f"add_{known.command}_arguments")(parser)
    args = parser.parse_args(rest)
    return int(getattr(cli, f"run_{known.command}")(args))


if __name__ == "__main__":
    sys.exit(main())
