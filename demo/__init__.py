"""The PoseSynth demo (``bash scripts/demo.sh`` or ``python -m demo``): the whole path on real data.

It sits above ``datagen`` and ``pipeline`` (it runs the estimators on generated data), so it may import both.
"""
