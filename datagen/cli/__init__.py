"""Command lines of datagen: every argparse entry point (``python -m datagen ...`` and its aliases)."""
