"""Archives extracted once for every process of every command (FMUs, SSP archives).

pipo-cosim's cache folder (``cache_root``: ``$PIPO_COSIM_CACHE``, else
``~/.cache/pipo-cosim``) holds under ``<kind>/<key>`` each archive extracted, named by its
content: the SHA-256 of its bytes (``digest_of``: SSP archives), or for an FMU its resolved
path and the CRC-32 and size of every member as its zip directory lists them
(``zip_key``: no file read again, and two copies of one FMU stay two libraries in a
process, as two extractions were before). A changed file gets a folder of its own, an
unchanged one, opened again by any process, is not extracted again (the FMUs of a run:
0.025 s, and their removal at its end). A folder is extracted into a temporary sibling
(a name starting with ".") and renamed into place whole, so one that is there is complete;
when two processes extract the same archive at once, the first rename wins and the other's
copy is removed. Each use touches the folder (``touch``); beyond ``KEEP`` folders of a
kind, those unused for ``IDLE_S`` are removed when a new one is made, each renamed out of
place first (so that no half-removed folder is ever found complete), and temporary ones
left by a killed process after ``STALE_S``. libcosim's persistent file cache keeps unpacked
FMUs the same way.
"""
from __future__ import annotations

import os
import shutil
import tempfile
import time
import zlib
from pathlib import Path

KEEP = 64                  # folders of a kind kept without regard to their age
IDLE_S = 86400.0           # s unused after which a folder beyond KEEP is removed
STALE_S = 3600.0           # s after which a temporary folder (a process killed while extracting) is removed


def cache_root() -> Path:
    """pipo-cosim's cache folder, absolute: ``$PIPO_COSIM_CACHE``, else ``~/.cache/pipo-cosim``."""
    env = os.environ.get("PIPO_COSIM_CACHE")
    return (Path(env).expanduser() if env else Path.home() / ".cache" / "pipo-cosim").absolute()


def digest_of(path: Path, length: int = 16) -> str:
    """The first ``length`` hex digits of the SHA-256 of the file's bytes."""
    import hashlib                # SSP archives only: an FMU is named by its zip directory (zip_key)
    with open(path, "rb") as fh:
        return hashlib.sha256(fh.read()).hexdigest()[:length]


def zip_key(path: Path, zf) -> str:
    """16 hex digits naming the zip archive ``zf`` opened from ``path``: two checksums
    (CRC-32, Adler-32) of its resolved path and of each member's name, CRC-32 and sizes."""
    listed = "\0".join([os.path.realpath(path)] + [f"{i.filename}\0{i.CRC:08x}\0{i.file_size}\0{i.compress_size}"
                                                   for i in zf.infolist()]).encode("utf-8", "surrogateescape")
    return f"{zlib.crc32(listed):08x}{zlib.adler32(listed):08x}"


def extracted(path: Path, kind: str, key: str, complete: str, extract) -> Path | None:
    """The folder ``cache_root()/kind/key`` holding the archive at ``path`` as
    ``extract(folder)`` writes it; one already there is used when it holds ``complete``
    (a relative path). None when the cache folder cannot be written (the caller extracts
    elsewhere); what ``extract`` raises (a refused archive) is raised, nothing left."""
    folder = cache_root() / kind / key
    if (folder / complete).exists():
        touch(folder)
        return folder
    try:
        folder.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}-", dir=folder.parent))
    except OSError:
        return None
    try:
        extract(str(tmp))
        if folder.exists() and not (folder / complete).exists():   # an incomplete one left by hand
            _remove(folder)
        try:
            os.replace(tmp, folder)
        except OSError:
            pass               # another process put the same archive in place first
    except OSError:            # a full disk, a folder made read-only meanwhile: the caller's own folder then
        return None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    if not (folder / complete).exists():
        return None
    prune(folder.parent, keep=folder.name)
    return folder


def touch(folder: Path) -> None:
    """Mark a cache folder as used now."""
    try:
        os.utime(folder)
    except OSError:
        pass


def _remove(folder: Path) -> None:
    """Rename ``folder`` out of place (a temporary name), then remove it: never found half
    removed. A folder that cannot be renamed (a library loaded from it, on Windows) stays."""
    gone = folder.with_name(f".{folder.name}-removed-{os.getpid()}")
    try:
        os.replace(folder, gone)
    except OSError:
        return
    shutil.rmtree(gone, ignore_errors=True)


def prune(parent: Path, keep: str = "") -> None:
    """Beyond the ``KEEP`` most recently used folders of ``parent``, remove those unused
    for ``IDLE_S`` (never ``keep``), and temporary folders older than ``STALE_S``."""
    try:
        listed = [(e.stat(follow_symlinks=False).st_mtime, e) for e in os.scandir(parent)
                  if e.is_dir(follow_symlinks=False) and e.name != keep]
    except OSError:
        return
    now = time.time()
    for mtime, entry in listed:
        if entry.name.startswith(".") and now - mtime > STALE_S:
            shutil.rmtree(entry.path, ignore_errors=True)
    entries = sorted(((m, e) for m, e in listed if not e.name.startswith(".")), key=lambda pair: pair[0],
                     reverse=True)
    for mtime, entry in entries[KEEP - 1:]:
        if now - mtime > IDLE_S:
            _remove(Path(entry.path))
