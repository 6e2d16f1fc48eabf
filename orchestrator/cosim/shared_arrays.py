"""Large numpy arrays between a process and its forked helper through shared memory.

``Regions.make()``, called before the fork, maps two anonymous shared regions, one for each
side to write into; both processes see the same pages. ``dumps`` pickles an array whose
memory lies in either region as its place there (region, offset, shape, strides, dtype),
and copies any other large array into the writer's own region first (bump allocation,
never reused: a command hands over a few large arrays, and every view handed out stays
valid for the life of both processes). The reader rebuilds each as a view of the same
memory (``_view``): no copy, and none through the pipe. A copy made for the hand-over is
the receiver's alone (writeable); an array sent by its place is memory another view may
hold, so the receiver's view of it is read-only, and the sender must leave it unchanged
until the work is done (as any array shared between threads). Small arrays (under
``MIN_BYTES``), arrays of Python objects, and any array once a region is full are pickled
as usual.

On the paper's three-floor run this is the hand-over of the result to the helper for its
plot: 6.6 MB pickled and piped (about 20 ms of the command's time after its loop) become a
copy into the region of 1-2 ms. The pages are the kernel's shared memory: they are made
when first written, and freed once the child has ended and no view of them is left here
(``Regions.close`` drops this process's own reference).
"""
from __future__ import annotations

import io
import itertools
import mmap
import pickle

import numpy as np

MIN_BYTES = 1 << 16            # smaller arrays travel in the pickle itself
REGION_BYTES = 1 << 28         # 256 MiB of address space for each side
_ALIGN = 64
_OPEN: dict = {}               # token -> Regions, in this process (and, by the fork, the child)
_TOKENS = itertools.count()


class Region:
    """One anonymous shared mapping and how much of it is handed out."""

    def __init__(self, size: int):
        self.map = mmap.mmap(-1, size)                  # MAP_SHARED | MAP_ANONYMOUS
        self.bytes = np.frombuffer(self.map, np.uint8)
        self.start = self.bytes.__array_interface__["data"][0]
        self.size = size
        self.used = 0

    def offset_of(self, a: np.ndarray) -> int | None:
        """Where ``a``'s memory begins in this region (None: it is not all in it)."""
        if a.size == 0:
            return None
        first = a.__array_interface__["data"][0]
        low, high = first, first + a.itemsize
        for n, stride in zip(a.shape, a.strides):
            if stride < 0:
                low += (n - 1) * stride
            else:
                high += (n - 1) * stride
        if self.start <= low and high <= self.start + self.size:
            return first - self.start
        return None

    def take(self, nbytes: int) -> int | None:
        """The offset of ``nbytes`` new bytes (None: the region is full)."""
        offset = -(-self.used // _ALIGN) * _ALIGN
        if offset + nbytes > self.size:
            return None
        self.used = offset + nbytes
        return offset


class Regions:
    """The two regions of a helper: ``regions[0]`` written by the parent, ``[1]`` by the child."""

    def __init__(self, token: int, regions: tuple):
        self.token, self.regions = token, regions

    @classmethod
    def make(cls, size: int = REGION_BYTES) -> "Regions | None":
        """Both regions, before the fork; None where the system refuses the mappings."""
        try:
            regions = (Region(size), Region(size))
        except (OSError, ValueError):
            return None
        token = next(_TOKENS)
        _OPEN[token] = made = cls(token, regions)
        return made

    def close(self) -> None:
        """No more arrays through these regions: the mappings go once no array views them."""
        _OPEN.pop(self.token, None)

    def dumps(self, obj, side: int) -> bytes:
        """``obj`` pickled (highest protocol), its large arrays by their place in a region;
        ``side``: 0 in the parent, 1 in the child (the region this process writes)."""
        out = io.BytesIO()
        _Pickler(out, self, side).dump(obj)
        return out.getvalue()


class _Pickler(pickle.Pickler):
    def __init__(self, file, regions: Regions, side: int):
        super().__init__(file, protocol=pickle.HIGHEST_PROTOCOL)
        self.shared, self.side = regions, side

    def reducer_override(self, obj):
        if type(obj) is not np.ndarray or obj.nbytes < MIN_BYTES or obj.dtype.hasobject:
            return NotImplemented
        for k, region in enumerate(self.shared.regions):
            offset = region.offset_of(obj)
            if offset is not None:        # memory another view may hold: the receiver's is read-only
                return _view, (self.shared.token, k, offset, obj.shape, obj.strides, obj.dtype, False)
        own = self.shared.regions[self.side]
        offset = own.take(obj.nbytes)
        if offset is None:
            return NotImplemented
        copy = np.ndarray(obj.shape, obj.dtype, buffer=own.map, offset=offset)
        copy[...] = obj
        return _view, (self.shared.token, self.side, offset, copy.shape, copy.strides, copy.dtype, True)


def _view(token: int, side: int, offset: int, shape: tuple, strides: tuple, dtype, writeable: bool) -> np.ndarray:
    """The array at ``offset`` of region ``side`` of the helper ``token`` (unpickling):
    writeable when it is a copy made for this hand-over alone."""
    region = _OPEN[token].regions[side]
    view = np.ndarray(shape, dtype, buffer=region.map, offset=offset, strides=strides)
    view.flags.writeable = writeable
    return view
