"""The PoseSynth data set: manifest, download (``python -m datagen.data fetch``) and checks.

The data directory (mocap, bodies, photos, fisheye calibrations; see :mod:`datagen.core.paths`)
is not shipped with the code: ``manifest.json`` pins every file to a GitHub commit and a
sha256 prefix, and :func:`fetch` downloads it (resumable, checked, atomic). stdlib only.
"""

from datagen.core.data.fetch import Failure, FetchReport, fetch
from datagen.core.data.manifest import (
    MANIFEST_PATH,
    URL_TEMPLATE,
    Entry,
    Manifest,
    ManifestError,
    check_relpath,
    load_manifest,
    select,
    verify,
)

__all__ = [
    "MANIFEST_PATH",
    "URL_TEMPLATE",
    "Entry",
    "Failure",
    "FetchReport",
    "Manifest",
    "ManifestError",
    "check_relpath",
    "fetch",
    "load_manifest",
    "select",
    "verify",
]
