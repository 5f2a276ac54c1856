"""``python -m demo`` (also ``python -m datagen.demo``, see ``datagen.ENTRY_ALIASES``); the CLI is :mod:`demo.cli`."""

if __name__ == "__main__":
    import sys

    from demo.cli import main

    sys.exit(main())
