#!/usr/bin/env bash
# Install everything PoseSynth needs on a fresh Debian 12 machine (idempotent).
#
#   * Debian's Blender binary (3.4.1) for the `blender -b --python ...` path;
#   * .venv        Python 3.11 + bpy 5.0.1 + torch (CPU) + OpenCV/OpenEXR: the main environment;
#   * .venv-bpy42  Python 3.11 + bpy 4.2 LTS: the second leg of the Blender test matrix.
#
# Each environment is installed from its lock file (requirements/lock-*.txt) and is
# only reinstalled when the lock file changes. Set POSESYNTH_PYTHON to choose the
# Python 3.11 interpreter.
set -euo pipefail
cd "$(dirname "$0")/.."

log() { printf '[setup] %s\n' "$*"; }

as_root() {
    if [ "$(id -u)" = 0 ]; then "$@"; else sudo "$@"; fi
}

apt_install() {
    log "apt-get install $*"
    as_root apt-get update -qq
    DEBIAN_FRONTEND=noninteractive as_root apt-get install -y -qq --no-install-recommends "$@" >/dev/null
}

if ! command -v blender >/dev/null 2>&1; then
    apt_install blender
fi

PYTHON="${POSESYNTH_PYTHON:-}"
if [ -z "$PYTHON" ]; then
    for candidate in python3.11 python3; do
        if command -v "$candidate" >/dev/null 2>&1 &&
            "$candidate" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))'; then
            PYTHON="$candidate"
            break
        fi
    done
fi
if [ -z "$PYTHON" ]; then
    apt_install python3.11 python3.11-venv
    PYTHON=python3.11
fi
if ! "$PYTHON" -c 'import venv, ensurepip' >/dev/null 2>&1; then
    apt_install python3.11-venv
fi

make_venv() {
    local dir="$1" lock="$2"
    local want have=""
    want="$(sha256sum "$lock" | cut -d' ' -f1)"
    [ -f "$dir/.posesynth-lock" ] && have="$(cat "$dir/.posesynth-lock")"
    if [ -x "$dir/bin/python" ] && [ "$want" = "$have" ]; then
        log "$dir is up to date with $lock"
        return
    fi
    log "creating $dir from $lock (a few minutes on a fresh machine)"
    rm -rf "$dir"
    "$PYTHON" -m venv "$dir"
    # The lock is a complete `pip freeze`, so it is installed with --no-deps: mediapipe's declared
    # dependencies (opencv-contrib-python, which would overwrite opencv-python-headless's cv2; jax,
    # jaxlib, sentencepiece, sounddevice; protobuf<5) must not be pulled in (requirements/bpy50.in).
    "$dir/bin/python" -m pip install -q --disable-pip-version-check --no-deps -r "$lock" \
        2> >(grep -v "is ignored: it is neither" >&2)
    # Check the lock is complete. `pip check` is expected to report only mediapipe 0.10.21:
    # "requires jax / jaxlib / opencv-contrib-python / sentencepiece / sounddevice, which is not
    # installed" and "has requirement protobuf<5,>=4.25.3, but you have protobuf 6.33.6" (all
    # deliberate, see requirements/bpy50.in). Anything else means the lock is missing a package.
    local unexpected
    unexpected="$("$dir/bin/pip" check --disable-pip-version-check 2>&1 | grep -v '^mediapipe 0\.10\.21 ' \
        | grep -v '^No broken requirements found' || true)"
    if [ -n "$unexpected" ]; then
        printf '[setup] %s is incomplete or inconsistent (pip check):\n%s\n' "$lock" "$unexpected" >&2
        exit 1
    fi
    echo "$want" > "$dir/.posesynth-lock"
}

# `import bpy` must work in each environment, with the version its lock pins: show the error otherwise.
check_bpy() {
    local dir="$1" want="$2" got
    if ! got="$("$dir/bin/python" -c 'import bpy; print(bpy.app.version_string)' 2>&1)"; then
        printf '[setup] %s: `import bpy` failed:\n%s\n' "$dir" "$got" >&2
        exit 1
    fi
    got="$(printf '%s\n' "$got" | tail -n1)"
    case "$got" in
        "$want"*) log "$dir: bpy $got" ;;
        *) printf '[setup] %s: bpy %s, expected %s\n' "$dir" "$got" "$want" >&2; exit 1 ;;
    esac
}

make_venv .venv requirements/lock-bpy50.txt
make_venv .venv-bpy42 requirements/lock-bpy42.txt
check_bpy .venv 5.0
check_bpy .venv-bpy42 4.2

# The data set (mocap, bodies, photos, calibrations): fetched into the per-user data directory when
# no data directory is found ($POSESYNTH_DATA_DIR, ../shared/data next to the checkout, or the XDG one).
if ! .venv/bin/python -m datagen.data where >/dev/null; then
    log "no complete data directory found: python -m datagen.data fetch (resumable; see docs/data.md)"
    .venv/bin/python -m datagen.data fetch
fi
log "done: blender $(blender --version 2>/dev/null | head -n1 | cut -d' ' -f2), .venv, .venv-bpy42, data in $(.venv/bin/python -c 'from datagen.core.paths import data_dir; print(data_dir())')"
