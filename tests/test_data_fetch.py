"""``python -m datagen.data``: manifest, resumable checked fetch, data-dir order (bpy-free, local only).

Every download goes to a ``ThreadingHTTPServer`` on 127.0.0.1 serving a mirror built in
``tmp_path`` from a fixed sample of the shared data files; no traffic leaves the machine
(``POSESYNTH_DATA_MIRROR`` points at a closed local port as a guard, proxies are bypassed).
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import re
import shutil
import subprocess
import sys
import threading
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field, replace
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path, PurePosixPath
from urllib.parse import unquote, urlsplit

import pytest

from datagen.core import paths
from datagen.core.data import Entry, ManifestError, fetch, load_manifest, verify
from datagen.core.data.fetch import resolve_dest, resolve_mirror
from datagen.core.data.manifest import MANIFEST_PATH, PARTIAL_DIR, as_manifest, dumps_manifest, parse_only, select
from tests.script_loading import load_script

DATA = paths.data_dir()
#: A fixed sample of small files from four groups (the first one is split for the resume tests).
SAMPLE = (
    "mocap/cmu_asfamc/01.asf",
    "bodies/makehuman/rigs/cmu_mb_t-pose.json",
    "images/mpii/052475643.jpg",
    "fisheye/ego_mpi/globalegomocap_new_fisheye.json",
)
RESUMED = SAMPLE[0]
FAST = {"retries": 2, "backoff": 0.01, "timeout": 10.0, "quiet": True}


@dataclass
class Mirror:
    """The local mirror: its folder, URL, the requests it saw and how it misbehaves."""

    root: Path
    url: str = ""
    requests: list[tuple[str, str | None]] = field(default_factory=list)
    drop_first: set[str] = field(default_factory=set)
    ignore_range: bool = False
    lock: threading.Lock = field(default_factory=threading.Lock)

    def requests_for(self, rel: str) -> list[str | None]:
        """The Range headers of the requests for ``rel`` (None: no Range)."""
        return [r for p, r in self.requests if p == rel]


def _handler(mirror: Mirror) -> type[BaseHTTPRequestHandler]:
    class Handler(BaseHTTPRequestHandler):
        """GET with ``Range: bytes=N-`` support (SimpleHTTPRequestHandler has none)."""

        def do_GET(self) -> None:
            rel = unquote(urlsplit(self.path).path).lstrip("/")
            rng = self.headers.get("Range")
            with mirror.lock:
                mirror.requests.append((rel, rng))
                drop = rel in mirror.drop_first
                mirror.drop_first.discard(rel)
            path = mirror.root / rel
            if ".." in rel.split("/") or not path.is_file():
                self.send_error(404)
                return
            data = path.read_bytes()
            start = 0
            m = re.fullmatch(r"bytes=(\d+)-", rng or "")
            if m and not mirror.ignore_range:
                start = int(m.group(1))
                if start >= len(data):
                    self.send_response(416)
                    self.send_header("Content-Range", f"bytes */{len(data)}")
                    self.send_header("Content-Length", "0")
                    self.end_headers()
                    return
                self.send_response(206)
                self.send_header("Content-Range", f"bytes {start}-{len(data) - 1}/{len(data)}")
            else:
                self.send_response(200)
            body = data[start:]
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body[: len(body) // 2] if drop else body)  # drop: half, then the connection closes

        def log_message(self, *args: object) -> None:
            pass

    return Handler


@pytest.fixture(autouse=True)
def _local_only(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("no_proxy", "*")
    monkeypatch.setenv("NO_PROXY", "*")
    monkeypatch.setenv("POSESYNTH_DATA_MIRROR", "http://127.0.0.1:9")  # guard: a forgotten mirror fails locally


@pytest.fixture
def entries() -> list[Entry]:
    by_path = {e.path: e for e in load_manifest().entries}
    return [by_path[p] for p in SAMPLE]


@pytest.fixture
def mirror(tmp_path: Path) -> Iterator[Mirror]:
    mirror = Mirror(tmp_path / "mirror")
    for rel in SAMPLE:
        (mirror.root / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(DATA / rel, mirror.root / rel)
    server = ThreadingHTTPServer(("127.0.0.1", 0), _handler(mirror))
    server.daemon_threads = True
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
    thread.start()
    mirror.url = f"http://127.0.0.1:{server.server_address[1]}/"
    yield mirror
    server.shutdown()
    server.server_close()


def _same(dest: Path, rel: str) -> bool:
    return (dest / rel).read_bytes() == (DATA / rel).read_bytes()


def test_full_fetch_is_byte_identical(mirror: Mirror, entries: list[Entry], tmp_path: Path) -> None:
    dest = tmp_path / "dest"
    report = fetch(entries, dest, mirror=mirror.url, **FAST)
    assert report.ok and report.fetched == sorted(SAMPLE) and not report.skipped
    assert report.bytes_downloaded == sum(e.size for e in entries)
    assert all(_same(dest, rel) for rel in SAMPLE)
    assert verify(dest, entries) == []
    assert not (dest / PARTIAL_DIR).exists()
    assert all(r is None for _, r in mirror.requests) and len(mirror.requests) == len(SAMPLE)


def test_rerun_skips_complete_files(mirror: Mirror, entries: list[Entry], tmp_path: Path) -> None:
    dest = tmp_path / "dest"
    fetch(entries, dest, mirror=mirror.url, **FAST)
    mirror.requests.clear()
    report = fetch(entries, dest, mirror=mirror.url, **FAST)
    assert report.ok and report.skipped == sorted(SAMPLE) and not report.fetched
    assert mirror.requests == []


def test_dropped_connection_resumes_with_range(mirror: Mirror, entries: list[Entry], tmp_path: Path) -> None:
    dest = tmp_path / "dest"
    mirror.drop_first.add(RESUMED)
    report = fetch(entries, dest, mirror=mirror.url, **FAST)
    assert report.ok, report.failed
    half = (DATA / RESUMED).stat().st_size // 2
    assert mirror.requests_for(RESUMED) == [None, f"bytes={half}-"]
    assert all(_same(dest, rel) for rel in SAMPLE)


def test_preplaced_part_resumes_with_range(mirror: Mirror, entries: list[Entry], tmp_path: Path) -> None:
    dest = tmp_path / "dest"
    data = (DATA / RESUMED).read_bytes()
    part = dest / PARTIAL_DIR / (RESUMED + ".part")
    part.parent.mkdir(parents=True)
    part.write_bytes(data[:1000])
    report = fetch(entries, dest, mirror=mirror.url, **FAST)
    assert report.ok and RESUMED in report.fetched
    assert mirror.requests_for(RESUMED) == ["bytes=1000-"]
    assert report.bytes_downloaded == sum(e.size for e in entries) - 1000
    assert _same(dest, RESUMED) and not part.exists()


def test_server_ignoring_range_restarts_the_file(mirror: Mirror, entries: list[Entry], tmp_path: Path) -> None:
    dest = tmp_path / "dest"
    mirror.ignore_range = True
    part = dest / PARTIAL_DIR / (RESUMED + ".part")
    part.parent.mkdir(parents=True)
    part.write_bytes((DATA / RESUMED).read_bytes()[:1000])
    assert fetch(entries, dest, mirror=mirror.url, **FAST).ok
    assert mirror.requests_for(RESUMED) == ["bytes=1000-"]  # answered 200: the file was rewritten
    assert _same(dest, RESUMED)


def test_stale_part_is_discarded_and_refetched(mirror: Mirror, entries: list[Entry], tmp_path: Path) -> None:
    dest = tmp_path / "dest"
    part = dest / PARTIAL_DIR / (RESUMED + ".part")
    part.parent.mkdir(parents=True)
    part.write_bytes(b"x" * 1000)  # not a prefix of the real file
    assert fetch(entries, dest, mirror=mirror.url, **FAST).ok
    assert mirror.requests_for(RESUMED) == ["bytes=1000-", None]
    assert _same(dest, RESUMED)


def test_corrupted_file_is_rejected(mirror: Mirror, entries: list[Entry], tmp_path: Path) -> None:
    dest = tmp_path / "dest"
    bad = SAMPLE[2]
    raw = bytearray((mirror.root / bad).read_bytes())
    raw[100] ^= 0xFF  # same size, other bytes
    (mirror.root / bad).write_bytes(bytes(raw))
    report = fetch(entries, dest, mirror=mirror.url, **FAST)
    assert not report.ok and [f.path for f in report.failed] == [bad]
    failure = report.failed[0]
    expected = next(e for e in entries if e.path == bad).sha256_16
    got = hashlib.sha256(bytes(raw)).hexdigest()[:16]
    assert "checksum mismatch" in failure.reason and expected in failure.reason and got in failure.reason
    assert bad in str(failure) and failure.url in str(failure) and failure.url.endswith(bad)
    assert not (dest / bad).exists() and not (dest / PARTIAL_DIR / (bad + ".part")).exists()
    assert sorted(report.fetched) == sorted(set(SAMPLE) - {bad})


def test_missing_file_reports_404(mirror: Mirror, entries: list[Entry], tmp_path: Path) -> None:
    dest = tmp_path / "dest"
    gone = SAMPLE[3]
    (mirror.root / gone).unlink()
    report = fetch(entries, dest, mirror=mirror.url, **FAST)
    assert [f.path for f in report.failed] == [gone] and "404" in report.failed[0].reason
    assert len(mirror.requests_for(gone)) == 1  # not retried
    assert len(report.fetched) == len(SAMPLE) - 1 and not (dest / gone).exists()


def test_network_error_is_retried_then_reported(entries: list[Entry], tmp_path: Path) -> None:
    server = ThreadingHTTPServer(("127.0.0.1", 0), BaseHTTPRequestHandler)
    closed = f"http://127.0.0.1:{server.server_address[1]}"
    server.server_close()  # nothing listens there now
    report = fetch(entries[:1], tmp_path / "dest", mirror=closed, **{**FAST, "retries": 1})
    assert len(report.failed) == 1 and "network error" in report.failed[0].reason
    assert "gave up after 1 retries" in report.failed[0].reason


def test_only_selects_groups_and_prefixes(mirror: Mirror, entries: list[Entry], tmp_path: Path) -> None:
    report = fetch(entries, tmp_path / "a", only=["images"], mirror=mirror.url, **FAST)
    assert report.fetched == [SAMPLE[2]] and [p for p, _ in mirror.requests] == [SAMPLE[2]]
    assert [e.path for e in select(entries, parse_only(["mocap,fisheye/ego_mpi", "bodies"]))] == sorted(
        [SAMPLE[0], SAMPLE[1], SAMPLE[3]])
    with pytest.raises(ValueError, match="groups: bodies, fisheye, images, mocap"):
        select(entries, ["calibrations"])


@pytest.mark.parametrize("bad", ["/etc/passwd", "../outside", "mocap/../../x", "C:/x", "a\\b", "a//b", "./a",
                                 f"{PARTIAL_DIR}/x", ""])
def test_unsafe_manifest_paths_are_refused(entries: list[Entry], tmp_path: Path, bad: str) -> None:
    with pytest.raises(ManifestError):
        as_manifest([replace(entries[0], path=bad)])
    raw = {"files": [{**asdict(entries[0]), "path": bad}]}
    (tmp_path / "bad.json").write_text(json.dumps(raw))
    with pytest.raises(ManifestError):
        load_manifest(tmp_path / "bad.json")


def test_manifest_field_validation(entries: list[Entry]) -> None:
    for change in ({"sha256_16": "xyz"}, {"commit": "abc"}, {"size": "12"}, {"repo": "no-slash"},
                   {"group": "other"}, {"source_path": "../x"}):
        with pytest.raises(ManifestError):
            as_manifest([{**asdict(entries[0]), **change}])


def _cli(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "datagen.data", *args], capture_output=True, text=True,
                          timeout=60, cwd=paths.REPO_ROOT, env={**os.environ, **(env or {})}, check=False)


def test_cli_fetch_verify_where(mirror: Mirror, entries: list[Entry], tmp_path: Path) -> None:
    subset = tmp_path / "subset.json"
    subset.write_text(dumps_manifest(entries))
    dest = tmp_path / "dest"
    common = ["--manifest", str(subset), "--dest", str(dest), "--jobs", "2"]
    done = _cli("fetch", "--mirror", mirror.url, *common)
    assert done.returncode == 0, done.stderr
    assert f"fetch: {len(SAMPLE)}/{len(SAMPLE)} files" in done.stderr  # plain progress off a terminal
    assert all(_same(dest, rel) for rel in SAMPLE)
    assert _cli("verify", "--dir", str(dest), "--manifest", str(subset)).returncode == 0
    (dest / SAMPLE[1]).write_bytes(b"{}")
    bad = _cli("verify", "--dir", str(dest), "--manifest", str(subset))
    assert bad.returncode == 1 and SAMPLE[1] in bad.stdout
    where = _cli("where", env={"POSESYNTH_DATA_DIR": str(dest)})
    assert where.returncode == 1 and str(dest.resolve()) in where.stdout and "complete:     no" in where.stdout
    # a server file of the wrong size: exit 1 at once (no retries), the message names the file and its URL
    (dest / SAMPLE[1]).unlink()
    (mirror.root / SAMPLE[1]).write_bytes(b"{}")
    mirror.requests.clear()
    failed = _cli("fetch", "--mirror", mirror.url, *common)
    assert failed.returncode == 1 and SAMPLE[1] in failed.stderr and "size mismatch" in failed.stderr
    assert mirror.requests_for(SAMPLE[1]) == [None] and not (dest / SAMPLE[1]).exists()
    assert mirror.url + SAMPLE[1] in failed.stderr
    assert _cli("fetch", "--only", "nonsense", *common).returncode == 2
    assert _cli("fetch", "--mirror", "ftp://example.org", *common).returncode == 2
    assert _cli("fetch", *common, "--jobs", "0").returncode == 2


def test_plain_progress_lines(mirror: Mirror, entries: list[Entry], tmp_path: Path) -> None:
    out = io.StringIO()
    fetch(entries, tmp_path / "dest", mirror=mirror.url, stream=out, bar=False, retries=0)
    assert out.getvalue().strip().splitlines()[-1].startswith(f"fetch: {len(SAMPLE)}/{len(SAMPLE)} files")


def test_data_dir_order_and_fetch_default(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "xdg"))
    xdg = (tmp_path / "xdg" / "posesynth" / "data").resolve()
    assert paths.xdg_data_dir() == xdg
    monkeypatch.setenv(paths.DATA_DIR_ENV, str(tmp_path / "env"))
    assert paths.data_dir_origin() == ((tmp_path / "env").resolve(), "env")
    assert resolve_dest(None) == (tmp_path / "env").resolve()
    assert resolve_dest(tmp_path / "d") == (tmp_path / "d").resolve()
    monkeypatch.delenv(paths.DATA_DIR_ENV)
    assert resolve_dest(None) == xdg  # fetch never writes into the shared development copy
    monkeypatch.setattr(paths, "SHARED_DATA_DIR", tmp_path / "shared")
    assert paths.data_dir() == xdg  # nothing exists: the XDG folder, where fetch would put it
    with pytest.raises(FileNotFoundError, match=re.escape("python -m datagen.data fetch")):
        paths.data_path("mocap", "nope.bvh")
    (tmp_path / "shared").mkdir()
    assert paths.data_dir_origin() == ((tmp_path / "shared").resolve(), "shared")
    monkeypatch.setenv("XDG_DATA_HOME", "relative/ignored")
    assert paths.xdg_data_dir() == (Path.home() / ".local/share/posesynth/data").resolve()
    assert resolve_mirror(str(tmp_path)) == tmp_path.resolve().as_uri()
    assert resolve_mirror(None) == "http://127.0.0.1:9"  # from POSESYNTH_DATA_MIRROR


def test_committed_manifest_is_generated_from_sources() -> None:
    sources = DATA / "SOURCES.md"
    assert sources.is_file(), f"{sources} is missing: the manifest cannot be checked"
    script = load_script(paths.REPO_ROOT / "scripts" / "make_data_manifest.py")
    text, _warnings = script.build(sources)
    assert MANIFEST_PATH.read_text(encoding="utf-8") == text, "rerun scripts/make_data_manifest.py"


def test_sources_rows_are_validated_with_line_numbers(tmp_path: Path) -> None:
    script = load_script(paths.REPO_ROOT / "scripts" / "make_data_manifest.py")
    lines = (DATA / "SOURCES.md").read_text(encoding="utf-8").splitlines()
    row = next(i for i, line in enumerate(lines) if line.startswith(f"| {SAMPLE[0]} |"))
    lines[row] = lines[row].replace(" | 7314 | ", " | 7k | ", 1)
    (tmp_path / "SOURCES.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    with pytest.raises(script.SourcesError, match=rf"SOURCES.md:{row + 1}: size '7k' is not an integer"):
        script.parse_sources(tmp_path / "SOURCES.md")


def test_manifest_matches_the_data_dir() -> None:
    manifest = load_manifest()
    assert {"mocap", "bodies", "images", "fisheye"} <= set(manifest.groups)
    for e in manifest.entries:  # a stat per file: cheap whatever the number of files
        assert (DATA / e.path).stat().st_size == e.size, e.path
    step = max(1, len(manifest.entries) // 20)
    sample = list(manifest.entries[::step][:20])
    assert verify(DATA, sample) == []  # sha256 of a fixed-size sample only


def test_demo_files_are_in_the_manifest() -> None:
    from datagen.bodies import makehuman as bodies_assets
    from datagen.bodies.gltf import QUATERNIUS_FILE
    from datagen.dataset import config
    from demo.estimates import DEFAULT_PHOTO
    from demo.geometry import DEFAULT_CLIP

    listed = {e.path for e in load_manifest().entries}
    named = [DEFAULT_CLIP.as_posix(), DEFAULT_PHOTO.as_posix(), QUATERNIUS_FILE,
             *bodies_assets.MAKEHUMAN_FILES.values()]
    assert [p for p in named if p not in listed] == []
    for pattern in config.DEFAULTS["motion"]["clips"]:
        depth = len(PurePosixPath(pattern).parts)
        assert any(PurePosixPath(p).match(pattern) and len(PurePosixPath(p).parts) == depth for p in listed), pattern
