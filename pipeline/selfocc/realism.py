"""``python -m pipeline.selfocc.realism``: the sim-to-real measurement (an entry point; the command line is
:mod:`pipeline.cli.realism`, the code :mod:`pipeline.selfocc.evaluation.realism`)."""

if __name__ == "__main__":
    from pipeline.cli.realism import main

    raise SystemExit(main())
