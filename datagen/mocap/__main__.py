"""``python -m datagen.mocap info FILE [--mapping NAME]`` (the command line: :mod:`datagen.cli.mocap`)."""

if __name__ == "__main__":
    import sys

    from datagen.cli.mocap import main

    sys.exit(main())
