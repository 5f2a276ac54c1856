"""``python -m pipeline.selfocc.part_detector`` (an entry point kept at its old path):
the command line is :mod:`pipeline.cli.part_detector`.

The code lives in :mod:`pipeline.selfocc.front_end.part_detector`; import it from there (this file imports nothing).
"""

if __name__ == "__main__":
    from pipeline.cli.part_detector import main

    raise SystemExit(main())
