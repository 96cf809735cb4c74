"""Reference data: the bunny the package ships, and where the full scan comes from.

``"bunny"`` is the copy inside the package (:data:`SHIPPED_BUNNY`): the Stanford
bunny decimated to 20,834 faces, so that the main command runs on a machine with no
network and no data folder (its source and licence: ``meshes/README.md`` beside it).

``"stanford-bunny"`` is the full-resolution scan, ``bun_zipper.ply`` (69,451 faces).
``bunny_path()`` looks for it, in order, in the folder named by
``ACTIVETOUCH_DATA_DIR``, in the user cache (``ACTIVETOUCH_CACHE_DIR`` or the
platform cache folder), and otherwise downloads the Stanford 3D Scanning
Repository's ``bunny.tar.gz`` with pooch, extracts
``bunny/reconstruction/bun_zipper.ply`` into the cache and checks its sha256.
"""

from __future__ import annotations

import hashlib
import os
import tarfile
import tempfile
from pathlib import Path

from ..errors import BackendError, DataError

__all__ = [
    "BUNNY_SHA256",
    "BUNNY_URL",
    "NAMED_MESHES",
    "SHIPPED_BUNNY",
    "bunny_path",
    "cache_dir",
    "fetch_archive_member",
    "file_sha256",
    "named_mesh_path",
]

BUNNY_URL = "http://graphics.stanford.edu/pub/3Dscanrep/bunny.tar.gz"
BUNNY_MEMBER = "bunny/reconstruction/bun_zipper.ply"
BUNNY_SHA256 = "442bdd8f35bf107005424bbd60100358cd57fa4711640766a5802a17d58f98ad"
BUNNY_NAMES = ("bun_zipper.ply", "stanford-bunny.ply")
#: The decimated bunny inside the package (binary PLY, metres, 20,834 faces).
SHIPPED_BUNNY = Path(__file__).resolve().parent / "meshes" / "bunny.ply"


def cache_dir() -> Path:
    """The user cache folder of activetouch (``ACTIVETOUCH_CACHE_DIR`` overrides)."""
    override = os.environ.get("ACTIVETOUCH_CACHE_DIR")
    if override:
        return Path(override)
    try:
        import pooch
    except ImportError:
        return Path.home() / ".cache" / "activetouch"
    return Path(pooch.os_cache("activetouch"))


def file_sha256(path: Path) -> str:
    """Hex sha256 of a file's bytes."""
    digest = hashlib.sha256()
    with path.open("rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _offline_advice(folder: Path) -> str:
    return (
        f"download {BUNNY_URL} on a machine with internet access, extract {BUNNY_MEMBER}, "
        f"and either put bun_zipper.ply in {folder} or set ACTIVETOUCH_DATA_DIR to the "
        "folder that holds it"
    )


def bunny_path(*, download: bool = True) -> Path:
    """Path of the Stanford bunny ``bun_zipper.ply`` (metres), fetched if needed.

    Parameters
    ----------
    download : bool
        Whether to download the archive when no local copy exists.

    Returns
    -------
    Path

    Raises
    ------
    DataError
        If the file is missing and cannot be downloaded, or its checksum is wrong.
    """
    data_dir = os.environ.get("ACTIVETOUCH_DATA_DIR")
    if data_dir:
        for name in BUNNY_NAMES:
            candidate = Path(data_dir) / name
            if candidate.is_file():
                return _verified(candidate)
    folder = cache_dir()
    cached = folder / BUNNY_NAMES[0]
    if cached.is_file():
        return _verified(cached)
    if not download:
        raise DataError(f"the Stanford bunny is not available offline; {_offline_advice(folder)}")
    return _download(folder)


#: Reference meshes found by name in the data folder or the cache (no download).
NAMED_MESHES = {"spot": ("spot.obj",), "teapot": ("teapot.obj",)}


def named_mesh_path(name: str) -> Path:
    """The file of a named reference mesh (``"spot"``, ``"teapot"``).

    Looked up in ``ACTIVETOUCH_DATA_DIR``, then the cache; there is no download.

    Raises
    ------
    DataError
        If the file is in neither.
    """
    folders = [Path(d) for d in (os.environ.get("ACTIVETOUCH_DATA_DIR"), str(cache_dir())) if d]
    for folder in folders:
        for file in NAMED_MESHES[name]:
            if (folder / file).is_file():
                return folder / file
    raise DataError(
        f"the reference mesh {name!r} ({NAMED_MESHES[name][0]}) is not in "
        f"{' or '.join(str(f) for f in folders)}: put it there, or set ACTIVETOUCH_DATA_DIR to its folder"
    )


def _verified(path: Path) -> Path:
    actual = file_sha256(path)
    if actual != BUNNY_SHA256:
        raise DataError(
            f"{path} is not the expected bun_zipper.ply: sha256 {actual}, expected {BUNNY_SHA256}. "
            "Delete it to download it again."
        )
    return path


def _download(folder: Path) -> Path:
    url = os.environ.get("ACTIVETOUCH_BUNNY_URL", BUNNY_URL)
    return fetch_archive_member(url, BUNNY_MEMBER, BUNNY_SHA256, folder / BUNNY_NAMES[0])


def fetch_archive_member(url: str, member: str, sha256: str, target: Path) -> Path:
    """Download a ``.tar.gz`` with pooch and extract one checked member to ``target``.

    The member is written to a temporary file beside ``target`` and moved into
    place only once its sha256 matches, so an interrupted or corrupted download
    never leaves a file that a later call would trust.

    Raises
    ------
    DataError
        If the download fails, the archive is unreadable or lacks ``member``, or
        the member's sha256 differs from ``sha256``.
    """
    try:
        import pooch
    except ImportError:
        raise BackendError("downloading needs pooch: run 'pip install pooch'") from None
    folder = target.parent
    advice = _offline_advice(folder)
    folder.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=folder) as tmp:
        try:
            archive = pooch.retrieve(
                url, known_hash=None, path=tmp, fname="archive.tar.gz", progressbar=False
            )
        except Exception as exc:  # requests and urllib raise many types; each means "no file"
            raise DataError(f"could not download {url} ({type(exc).__name__}: {exc}); {advice}") from None
        extracted = Path(tmp) / target.name
        try:
            with tarfile.open(archive, "r:gz") as tar:
                source = tar.extractfile(tar.getmember(member))
                if source is None:
                    raise KeyError(member)
                extracted.write_bytes(source.read())
        except (tarfile.TarError, KeyError, OSError, EOFError) as exc:
            raise DataError(
                f"the archive downloaded from {url} is corrupted or lacks {member} "
                f"({type(exc).__name__}: {exc}); {advice}"
            ) from None
        actual = file_sha256(extracted)
        if actual != sha256:
            raise DataError(
                f"{member} from {url} has sha256 {actual}, expected {sha256}: the download is "
                f"corrupted; {advice}"
            )
        os.replace(extracted, target)
    return target
