"""Which publications anybody reads: the stepping loop fetches outputs only for those.

On a fixed schedule (no jitter) every read the master will make is known in advance (see
``algorithm``'s semantics):

- a consumer at its communication point p reads, on a connection with delay d, the newest
  publication whose stamp is ``<= p - d`` (the stamp is the end of the producer's step, or
  its start on a Gauss-Seidel connection that runs with the order);
- the recorder at tick r reads the newest publication whose end stamp is ``<= r``.

So publication k (stamp s, the next one stamped s') is read on a connection iff the
consumer has a point p < stop with ``s + d <= p < s' + d``, and by the recorder iff there is
a record tick in ``[end_k, end_{k+1})``. A publication nobody reads is never fetched (its
``fmi2GetReal`` is skipped); every value any reader sees is the one it would see if all were
fetched. ``needed`` answers for a block of a node's steps at a time, vectorised, so memory
stays bounded on long runs; ``None`` means "fetch every step" (jittered schedules, or clocks
too long for 64-bit ticks).
"""
from __future__ import annotations

from itertools import chain, count

import numpy as np

from .sets import sorted_once

BLOCK = 1 << 15            # steps per computed block
_MAX_TICK = 1 << 62


def n_points(step: int, offset: int, stop: int) -> int:
    """Number of communication points (steps) of a regular node in [0, stop)."""
    if offset > 0:
        return 1 + (-(-(stop - offset) // step) if offset < stop else 0)
    return -(-stop // step)


def _points(step: int, offset: int, k: np.ndarray) -> np.ndarray:
    """Start ticks of steps ``k`` of a regular node (the short step [0, offset] first)."""
    if offset > 0:
        return np.where(k == 0, 0, offset + (k - 1) * step)
    return k * step


def _first_point_at_or_after(step: int, offset: int, x: np.ndarray) -> np.ndarray:
    """The consumer's first communication point >= x (ticks), elementwise."""
    if offset > 0:
        later = offset + -((offset - x) // step) * step
        return np.where(x <= 0, 0, np.where(x <= offset, offset, later))
    return np.where(x <= 0, 0, -((-x) // step) * step)


class ReadPlan:
    """Read masks of every node's publications, block by block."""

    def __init__(self, nodes, links, stop: int, gauss_seidel: bool, order, record_nodes=(), record_ticks=()):
        self.nodes = nodes
        self.stop = stop
        rank = {n: r for r, n in enumerate(order)}
        self.readers = [[] for _ in nodes]      # per producer: (consumer, delay, use_start)
        for ln in links:
            self.readers[ln.src].append((ln.dst, ln.delay, gauss_seidel and rank[ln.src] < rank[ln.dst]))
        self.recorded = set(record_nodes)
        self.record_ticks = sorted_once(np.asarray(record_ticks, dtype=np.int64))
        longest = max([stop] + [ln.delay for ln in links])
        self.exact = 2 * longest < _MAX_TICK and not any(n.jitter for n in nodes)

    def applies(self, i: int) -> bool:
        """Whether node i's fetches can be planned (else: fetch every step)."""
        return self.exact and not any(self.nodes[j].jitter for j, _, _ in self.readers[i])

    def needed(self, i: int, k0: int, k1: int) -> bytearray:
        """Mask of node i's steps k0 <= k < k1 (clipped at its last step): 1 where a reader
        will read the outputs published by that step."""
        node, stop = self.nodes[i], self.stop
        total = n_points(node.step, node.offset, stop)
        k1 = min(k1, total)
        if k1 <= k0:
            return bytearray()
        k = np.arange(k0, k1 + 2, dtype=np.int64)           # steps k0 .. k1 + 1
        start = _points(node.step, node.offset, k)
        start = np.where(k < total, start, stop)            # "point" `total` is the stop: the last end
        start = np.where(k > total, _MAX_TICK, start)       # beyond it, nothing
        n = k1 - k0
        s_start, s_end = start[:n], start[1:n + 1]          # stamps of step k's publication
        nxt_start = np.where(k[:n] + 1 < total, s_end, _MAX_TICK)   # stamps of step k + 1's
        nxt_end = start[2:]
        need = np.zeros(k1 - k0, dtype=bool)
        for j, delay, use_start in self.readers[i]:
            s, s_next = (s_start, nxt_start) if use_start else (s_end, nxt_end)
            reader = self.nodes[j]
            p = _first_point_at_or_after(reader.step, reader.offset, s + delay)
            need |= p < np.minimum(s_next + delay, stop)
        if i in self.recorded and len(self.record_ticks):
            idx = np.searchsorted(self.record_ticks, s_end, side="left")
            ok = idx < len(self.record_ticks)
            first = self.record_ticks[np.minimum(idx, len(self.record_ticks) - 1)]
            need |= ok & (first < nxt_end)
        return bytearray(need.view(np.uint8).tobytes())

    def flags(self, i: int):
        """Iterator over node i's steps, in order: true where the publication is read."""
        return chain.from_iterable(self.needed(i, k, k + BLOCK) for k in count(0, BLOCK))
