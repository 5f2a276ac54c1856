"""``python -m pipeline.selfocc.photos`` (an entry point kept at its old path):
the command line is :mod:`pipeline.cli.photos`.

The code lives in :mod:`pipeline.selfocc.evaluation.photos`; import it from there (this file imports nothing).
"""

if __name__ == "__main__":
    from pipeline.cli.photos import main

    raise SystemExit(main())
