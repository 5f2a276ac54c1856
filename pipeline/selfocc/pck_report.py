"""``python -m pipeline.selfocc.pck_report`` (an entry point kept at its old path):
the command line is :mod:`pipeline.cli.pck_report`.

The code lives in :mod:`pipeline.selfocc.evaluation.pck_report`; import it from there (this file imports nothing).
"""

if __name__ == "__main__":
    from pipeline.cli.pck_report import main

    raise SystemExit(main())
