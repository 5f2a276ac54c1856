"""``python -m pipeline.selfocc.stage3d`` (see :mod:`pipeline.cli.stage3d`)."""

if __name__ == "__main__":
    from pipeline.cli.stage3d import main

    raise SystemExit(main())
