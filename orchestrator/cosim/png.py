"""PNG files (ISO/IEC 15948) of 8-bit RGB images, written without an image library:
``png_bytes``. A plot's rows mostly repeat the row above, so every row gets the "Up"
filter; Pillow's encoder tries every filter on every row, three times the time for twice
the size on a run plot. The image data is compressed in ``PIECES`` parts at once, on
threads (zlib works without the interpreter lock), and joined into one zlib stream (each
part but the last ends on a flush to a byte boundary): 17 ms on one thread for a
three-floor run plot, about half that where a second core is free."""
from __future__ import annotations

import struct
import zlib
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from .figures import PNG_COMPRESS_LEVEL

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
PIECES = 2                      # parts compressed at once (the machines this runs on have two cores or more)
_PIECE_BYTES = 1 << 20          # below this a part is not worth a thread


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
            + _chunk(b"IDAT", deflate(memoryview(filtered).cast("B"), level)) + _chunk(b"IEND", b""))


def deflate(data: memoryview, level: int, pieces: int = PIECES) -> bytes:
    """The zlib stream (RFC 1950) of ``data``: what ``zlib.decompress`` reads back as
    ``data``, its raw deflate parts compressed at once on ``pieces`` threads."""
    n = len(data)
    pieces = max(1, min(pieces, n // _PIECE_BYTES))
    if pieces == 1:
        return zlib.compress(data, level)
    cuts = [n * k // pieces for k in range(pieces + 1)]

    def part(k: int) -> bytes:
        z = zlib.compressobj(level, zlib.DEFLATED, -15)
        body = z.compress(data[cuts[k]:cuts[k + 1]])
        return body + z.flush(zlib.Z_FINISH if k == pieces - 1 else zlib.Z_SYNC_FLUSH)

    with ThreadPoolExecutor(pieces - 1) as pool:
        rest = [pool.submit(part, k) for k in range(1, pieces)]
        check = pool.submit(zlib.adler32, data)          # after the parts on the threads
        first = part(0)
        parts = [first] + [job.result() for job in rest]
        adler = check.result()
    head = zlib.compress(b"", level)[:2]                 # CMF and FLG for this level
    return b"".join([head, *parts, struct.pack(">I", adler)])
