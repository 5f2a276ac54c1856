"""``python -m datagen.retarget report|sheet ...`` (the command line: :mod:`datagen.cli.retarget`)."""

if __name__ == "__main__":
    import sys

    from datagen.cli.retarget import main

    sys.exit(main())
