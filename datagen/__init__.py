"""PoseSynth data generation: mocap I/O, skeletons, cameras, retargeting, rendering.

Packages, each importing only those before it (DESIGN.md "Layering"): ``core`` (cameras,
calibration, geometry, files, paths), ``render`` (warps, Blender pinhole settings, conversions,
the skeleton drawer), ``mocap``, ``bodies``, ``retarget``, ``dataset``, ``blender`` and ``cli``.
All but ``datagen.blender`` are bpy-free: they import numpy (and torch where a differentiable
model is needed), never ``bpy``. Everything that touches Blender lives in ``datagen.blender``.

stdlib only: the Blender entry script (``datagen/__main__.py``) imports this package before it
has found the project's environment.
"""

import importlib.abc as _abc
import importlib.util as _util
import os as _os
import sys as _sys

__version__ = "0.1.0"

# Depth maps are OpenEXR files written and read through OpenCV, which only enables its EXR
# codec when this is set before the first EXR call.
_os.environ.setdefault("OPENCV_IO_ENABLE_OPENEXR", "1")

#: ``python -m`` names kept after their module moved: public name -> the module that runs.
ENTRY_ALIASES = {
    "datagen.coco": "datagen.cli.coco",
    "datagen.contact_sheet": "datagen.cli.contact_sheet",
    "datagen.data": "datagen.cli.data",
    "datagen.demo": "demo.__main__",
}


class _EntryAliases(_abc.MetaPathFinder):
    """Finds an :data:`ENTRY_ALIASES` name as the file of the module it stands for (last in ``sys.meta_path``)."""

    def find_spec(self, name, path=None, target=None):
        real = ENTRY_ALIASES.get(name)
        spec = _util.find_spec(real) if real else None
        if spec is None or not spec.origin:
            return None
        return _util.spec_from_file_location(name, spec.origin)


if not any(type(f).__name__ == "_EntryAliases" for f in _sys.meta_path):  # idempotent across add-on reloads
    _sys.meta_path.append(_EntryAliases())
