"""The digest of the helper package that every FMU bundles (standard library only: it is
imported inside FMUs, and by the build without the models or pythonfmu)."""
from __future__ import annotations

import os

try:        # the interpreter's own SHA-256, the same digest without loading OpenSSL (hashlib's
    from _sha256 import sha256      # first import, 3-4 ms in every process that hosts an FMU)
except ImportError:                 # Python 3.12 and later name the module _sha2
    try:
        from _sha2 import sha256
    except ImportError:             # an interpreter built without them
        from hashlib import sha256


def digest(items) -> str:
    """SHA-256 over ``items``, (relative path with "/", bytes) pairs, in path order."""
    h = sha256()
    for rel, data in sorted(items):
        h.update(rel.encode())
        h.update(data)
    return h.hexdigest()


def package_digest(root: str) -> str:
    """``digest`` of the .py files of the helper package at ``root``: a folder, or a folder
    inside a zip archive (``.../NAME.zip/PACKAGE``, where an FMU's entry script imports the
    package from)."""
    return digest(_sources(root))


def _sources(root: str) -> list:
    """[(path relative to ``root`` with "/", bytes)] of the .py files under ``root``."""
    if os.path.isdir(root):
        out = []
        for dirpath, dirnames, filenames in os.walk(root):
            dirnames[:] = [d for d in dirnames if d != "__pycache__"]
            for name in filenames:
                if name.endswith(".py"):
                    path = os.path.join(dirpath, name)
                    with open(path, "rb") as fh:
                        out.append((os.path.relpath(path, root).replace(os.sep, "/"), fh.read()))
        return out
    archive, sep, inner = root.replace(os.sep, "/").rpartition(".zip/")
    if not sep:
        return []
    import zipfile
    prefix = inner.rstrip("/") + "/"
    with zipfile.ZipFile(archive + ".zip") as zf:
        return [(name[len(prefix):], zf.read(name)) for name in zf.namelist()
                if name.startswith(prefix) and name.endswith(".py")]
