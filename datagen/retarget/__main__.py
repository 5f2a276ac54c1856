"""``python -m datagen.retarget report|sheet ...``: the command line bakes into Blender, so it lives in that layer."""

if __name__ == "__main__":
    import sys

    from datagen.blender.retarget_cli import main

    sys.exit(main())
