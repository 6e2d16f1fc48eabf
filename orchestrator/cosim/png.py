"""PNG files (ISO/IEC 15948) of 8-bit RGB images, written without an image library:
``png_bytes``. A plot's rows mostly repeat the row above, so every row gets the "Up"
filter; Pillow's encoder tries every filter on every row, three times the time for twice
the size on a run plot."""
from __future__ import annotations

import struct
import zlib

import numpy as np

from .figures import PNG_COMPRESS_LEVEL

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


def png_bytes(rgb_rows: np.ndarray, dpi: int, level: int = PNG_COMPRESS_LEVEL) -> bytes:
    """The PNG file of an (h, w, 3) uint8 image: 8-bit RGB, every row with the "Up" filter
    (its difference from the row above), zlib at ``level``, and the resolution ``dpi``
    (pHYs, in pixels per metre)."""
    image = np.ascontiguousarray(rgb_rows, dtype=np.uint8)
    h, w, _ = image.shape
    rows = image.reshape(h, 3 * w)
    filtered = np.empty((h, 3 * w + 1), np.uint8)
    filtered[:, 0] = 2                                   # filter type 2, "Up"
    filtered[0, 1:] = rows[0]                            # the row above the first is zeros
    np.subtract(rows[1:], rows[:-1], out=filtered[1:, 1:])   # modulo 256, as the standard's filter
    per_metre = round(dpi / 0.0254)
    return (PNG_SIGNATURE + _chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
            + _chunk(b"pHYs", struct.pack(">IIB", per_metre, per_metre, 1))
            + _chunk(b"IDAT", zlib.compress(filtered.tobytes(), level)) + _chunk(b"IEND", b""))
