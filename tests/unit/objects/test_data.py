"""The bunny's download path, against a local HTTP server on 127.0.0.1."""

from __future__ import annotations

import hashlib
import http.server
import io
import shutil
import tarfile
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest

import activetouch as at
from activetouch.objects import data
from activetouch.objects.data import SHIPPED_BUNNY as BUNNY


def _archive(member: str, payload: bytes) -> bytes:
    buffer = io.BytesIO()
    with tarfile.open(fileobj=buffer, mode="w:gz") as tar:
        info = tarfile.TarInfo(member)
        info.size = len(payload)
        tar.addfile(info, io.BytesIO(payload))
    return buffer.getvalue()


@pytest.fixture
def server(tmp_path: Path) -> Iterator[tuple[str, Path]]:
    root = tmp_path / "www"
    root.mkdir()

    class Quiet(http.server.SimpleHTTPRequestHandler):
        def __init__(self, *args: object, **kwargs: object) -> None:
            super().__init__(*args, directory=str(root), **kwargs)  # type: ignore[arg-type]

        def log_message(self, *args: object) -> None:
            pass

    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Quiet)
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{httpd.server_address[1]}", root
    finally:
        httpd.shutdown()
        httpd.server_close()


PAYLOAD = b"ply\nformat ascii 1.0\nend_header\n"
SHA = hashlib.sha256(PAYLOAD).hexdigest()


def test_fetches_and_verifies_a_member(server: tuple[str, Path], tmp_path: Path) -> None:
    url, root = server
    (root / "small.tar.gz").write_bytes(_archive(data.BUNNY_MEMBER, PAYLOAD))
    target = tmp_path / "cache" / "bun_zipper.ply"
    assert data.fetch_archive_member(f"{url}/small.tar.gz", data.BUNNY_MEMBER, SHA, target) == target
    assert target.read_bytes() == PAYLOAD
    assert list(target.parent.iterdir()) == [target]


def test_corrupted_archive(server: tuple[str, Path], tmp_path: Path) -> None:
    url, root = server
    good = _archive(data.BUNNY_MEMBER, PAYLOAD)
    (root / "broken.tar.gz").write_bytes(good[: len(good) // 2])
    target = tmp_path / "cache" / "bun_zipper.ply"
    with pytest.raises(at.DataError, match="corrupted"):
        data.fetch_archive_member(f"{url}/broken.tar.gz", data.BUNNY_MEMBER, SHA, target)
    assert not target.exists()


def test_wrong_checksum_and_missing_member(server: tuple[str, Path], tmp_path: Path) -> None:
    url, root = server
    (root / "other.tar.gz").write_bytes(_archive(data.BUNNY_MEMBER, b"tampered"))
    (root / "empty.tar.gz").write_bytes(_archive("bunny/README", b"x"))
    target = tmp_path / "cache" / "bun_zipper.ply"
    with pytest.raises(at.DataError, match=f"expected {SHA}"):
        data.fetch_archive_member(f"{url}/other.tar.gz", data.BUNNY_MEMBER, SHA, target)
    with pytest.raises(at.DataError, match=r"lacks bunny/reconstruction/bun_zipper\.ply"):
        data.fetch_archive_member(f"{url}/empty.tar.gz", data.BUNNY_MEMBER, SHA, target)
    assert not target.exists()


def test_bunny_path_downloads_into_the_cache_and_checks_the_real_hash(
    server: tuple[str, Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    url, root = server
    (root / "bunny.tar.gz").write_bytes(_archive(data.BUNNY_MEMBER, PAYLOAD))
    monkeypatch.delenv("ACTIVETOUCH_DATA_DIR", raising=False)
    monkeypatch.setenv("ACTIVETOUCH_BUNNY_URL", f"{url}/bunny.tar.gz")
    # A small stand-in archive cannot match the real bunny's sha256: rejected, nothing cached.
    with pytest.raises(at.DataError, match=data.BUNNY_SHA256):
        data.bunny_path()
    assert not (data.cache_dir() / "bun_zipper.ply").exists()


def test_offline_error_says_what_to_do(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("ACTIVETOUCH_DATA_DIR", raising=False)
    with pytest.raises(at.DataError) as info:
        data.bunny_path()
    message = str(info.value)
    assert (
        "could not download" in message and "ACTIVETOUCH_DATA_DIR" in message and data.BUNNY_MEMBER in message
    )
    with pytest.raises(at.DataError, match="not available offline"):
        data.bunny_path(download=False)


def test_data_dir_and_cache_are_searched(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # The shipped test bunny stands in for bun_zipper.ply, with its own hash as the expected one.
    monkeypatch.setattr(data, "BUNNY_SHA256", data.file_sha256(BUNNY))
    folder = tmp_path / "meshes"
    folder.mkdir()
    shutil.copy(BUNNY, folder / "stanford-bunny.ply")
    monkeypatch.setenv("ACTIVETOUCH_DATA_DIR", str(folder))
    assert data.bunny_path() == folder / "stanford-bunny.ply"
    model = at.ObjectModel.load("stanford-bunny")
    assert model.name == "stanford-bunny" and model.source["mesh"] == "stanford-bunny"
    monkeypatch.delenv("ACTIVETOUCH_DATA_DIR")
    shutil.copy(BUNNY, data.cache_dir() / "bun_zipper.ply")
    assert data.bunny_path(download=False) == data.cache_dir() / "bun_zipper.ply"


def test_a_wrong_local_file_is_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "bun_zipper.ply").write_bytes(b"not the bunny")
    monkeypatch.setenv("ACTIVETOUCH_DATA_DIR", str(tmp_path))
    with pytest.raises(at.DataError, match=r"not the expected bun_zipper\.ply"):
        data.bunny_path()


def test_the_shipped_bunny_needs_no_network_no_data_folder_and_no_cache(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # An empty data folder and cache, and a download address that cannot answer: "bunny" still loads,
    # from the package, and says which file it is.
    monkeypatch.setenv("ACTIVETOUCH_DATA_DIR", str(tmp_path / "nothing"))
    model = at.ObjectModel.load("bunny")
    assert model.source["mesh"] == "bunny"
    assert model.source["sha256"] == data.file_sha256(data.SHIPPED_BUNNY)
    assert len(model.faces) == 20834
    assert not list(data.cache_dir().iterdir())
    # The full scan is a different file, and without network it says how to get it.
    with pytest.raises(at.DataError, match="could not download"):
        at.ObjectModel.load("stanford-bunny")
