"""Start-up of every ``blender -b --python FILE`` entry script (standard library only).

Two things go wrong when a user runs an entry script in a Blender binary exactly as the
README writes it (no ``PYTHONPATH``, no ``--python-exit-code``):

* the Blender's Python lacks the project's dependencies: Debian's Blender runs the system
  Python 3.11 with no numpy; a Blender from blender.org bundles Python 3.11 with numpy but
  no OpenCV. :func:`ensure_dependencies` then finds the project's environment — ``.venv``
  (or another ``.venv-*`` folder, or the active ``$VIRTUAL_ENV``) next to the script whose
  Python major.minor matches Blender's — and puts its site-packages first on ``sys.path``
  (``bpy`` stays Blender's own: it is imported before any script runs). Where none
  matches it exits with status 2 and one message naming what to run.
* Blender reports success after a Python traceback unless ``--python-exit-code`` is given.
  :func:`run_entry` runs the script's ``main`` so that any exception, an import error
  included, prints its traceback and exits with status 1 (``SystemExit`` keeps its code).

This module imports nothing outside the standard library, so it can run before the
environment is found, and it does not import ``bpy`` (it also runs in plain Python).
"""

from __future__ import annotations

import importlib.util
import os
import site
import sys
import traceback
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

#: The repository root (the folder that holds ``datagen/``).
REPO_ROOT = Path(__file__).resolve().parents[2]

#: Modules a datagen entry script needs besides the standard library and bpy.
REQUIRED_MODULES: tuple[str, ...] = ("numpy", "cv2")

#: Exit status when no usable environment exists (bad set-up, like bad input).
EXIT_NO_ENVIRONMENT = 2
#: Exit status when the script raised.
EXIT_FAILED = 1


def _python_tag(version: Sequence[int] | None = None) -> str:
    major, minor = (version or sys.version_info)[:2]
    return f"python{major}.{minor}"


def candidate_environments(repo_root: Path = REPO_ROOT) -> list[Path]:
    """The virtual environments searched, in order: ``$VIRTUAL_ENV``, ``.venv``, ``.venv-*`` (sorted)."""
    found: list[Path] = []
    active = os.environ.get("VIRTUAL_ENV")
    if active:
        found.append(Path(active))
    found.append(repo_root / ".venv")
    found.extend(sorted(p for p in repo_root.glob(".venv-*") if p.is_dir()))
    return list(dict.fromkeys(found))


def environment_site_packages(env: Path, version: Sequence[int] | None = None) -> Path | None:
    """``env``'s site-packages for this Python's major.minor (``version``), or None if it has none."""
    site_dir = env / "lib" / _python_tag(version) / "site-packages"
    return site_dir if site_dir.is_dir() else None


def find_site_packages(repo_root: Path = REPO_ROOT, version: Sequence[int] | None = None) -> Path | None:
    """The first candidate environment's site-packages that matches the Python version."""
    for env in candidate_environments(repo_root):
        site_dir = environment_site_packages(env, version)
        if site_dir is not None:
            return site_dir
    return None


def missing_modules(modules: Iterable[str] = REQUIRED_MODULES) -> list[str]:
    """The modules of ``modules`` that this Python cannot import (found without importing them)."""
    missing = []
    for name in modules:
        try:
            if importlib.util.find_spec(name) is None:
                missing.append(name)
        except (ImportError, ValueError):
            missing.append(name)
    return missing


def _environments_seen(repo_root: Path) -> str:
    seen = []
    for env in candidate_environments(repo_root):
        versions = sorted(p.name for p in (env / "lib").glob("python3.*")) if (env / "lib").is_dir() else []
        if versions:
            seen.append(f"{env} ({', '.join(versions)})")
    return "; ".join(seen) if seen else "none"


def no_environment_message(missing: Sequence[str], repo_root: Path = REPO_ROOT) -> str:
    """The one message printed when no environment matches this Python."""
    tag = _python_tag()
    return (
        f"PoseSynth: this Blender runs Python {sys.version_info.major}.{sys.version_info.minor} "
        f"({sys.executable}), which cannot import {', '.join(missing)}, and no project environment for "
        f"{tag} was found next to {repo_root} (environments seen: {_environments_seen(repo_root)}). "
        f"Run `bash scripts/setup.sh` in {repo_root} (it creates .venv for Python 3.11, the Python of "
        "Blender 3.4 to 5.0), or create a .venv with the Python this Blender bundles."
    )


def add_site_packages(site_dir: Path, repo_root: Path = REPO_ROOT) -> None:
    """Put ``site_dir`` (with its ``.pth`` files) on ``sys.path`` right after the repository root.

    So the environment's numpy wins over one a Blender bundles, and the checkout's
    ``datagen`` over any installed copy.
    """
    before = list(sys.path)
    site.addsitedir(str(site_dir))
    added = [p for p in sys.path if p not in before]
    rest = [p for p in sys.path if p not in added]
    at = next((i + 1 for i, p in enumerate(rest) if p and Path(p).resolve() == repo_root.resolve()), 0)
    sys.path[:] = rest[:at] + added + rest[at:]
    importlib.invalidate_caches()


def ensure_dependencies(modules: Iterable[str] = REQUIRED_MODULES, repo_root: Path = REPO_ROOT) -> Path | None:
    """Make ``modules`` importable; returns the site-packages added (None if none was needed).

    Exits with status 2 and :func:`no_environment_message` when they are missing and no
    environment matches, or when the matching environment does not provide them either.
    """
    modules = tuple(modules)
    if str(repo_root) not in sys.path:
        sys.path.insert(0, str(repo_root))
    missing = missing_modules(modules)
    if not missing:
        return None
    site_dir = find_site_packages(repo_root)
    if site_dir is None:
        print(no_environment_message(missing, repo_root), file=sys.stderr, flush=True)
        raise SystemExit(EXIT_NO_ENVIRONMENT)
    add_site_packages(site_dir, repo_root)
    still = missing_modules(modules)
    if still:
        print(f"PoseSynth: {site_dir} does not provide {', '.join(still)}: the environment is incomplete; "
              f"run `bash scripts/setup.sh` in {repo_root}", file=sys.stderr, flush=True)
        raise SystemExit(EXIT_NO_ENVIRONMENT)
    return site_dir


def run_entry(main: Callable[[], object], modules: Iterable[str] = REQUIRED_MODULES) -> None:
    """Run an entry script's ``main`` and exit with its status; any exception exits 1.

    ``main`` returning an int gives that exit status; anything else (None, a path) gives 0.

    Works the same inside Blender (where an uncaught exception would otherwise leave the
    exit status at 0) and in plain Python. Never returns.
    """
    try:
        ensure_dependencies(modules)
        status = main()
    except SystemExit:
        sys.stdout.flush()
        raise
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr, flush=True)
        raise SystemExit(130) from None
    except BaseException:  # an import error or any failure: a traceback and a non-zero status
        traceback.print_exc()
        sys.stderr.flush()
        sys.stdout.flush()
        raise SystemExit(EXIT_FAILED) from None
    sys.stdout.flush()
    raise SystemExit(status if isinstance(status, int) and not isinstance(status, bool) else 0)
