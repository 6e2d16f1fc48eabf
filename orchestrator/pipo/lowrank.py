"""The leading singular values and vectors of a large matrix, as the modal fit needs them
(``analysis.modal_fit``): a randomized range finder (``leading_singular``) on a dense
matrix or on a Hankel matrix given by its samples (``Hankel``), whose products with a
block of vectors are correlations taken by FFT, never the matrix itself."""
from __future__ import annotations

import functools
import math

import numpy as np


class Hankel:
    """The ``rows`` x ``cols`` Hankel matrix ``a[i, j] = y[i + j]`` of the samples ``y``
    (at least ``rows + cols - 1`` of them) by its products: ``times(x)`` is ``a @ x`` and
    ``t_times(x)`` is ``a.T @ x``, each a correlation of y with x's columns by one real FFT
    of a length of at least ``rows + cols - 1`` (no wrap-around reaches the rows kept), to
    rounding the dense products (relative to the largest entry: 2e-15 on the modal fit's
    1000 x 501). A fit's 1500 samples, 32 columns: 0.3 ms a product where the dense one
    takes 0.8 ms, 2.4 ms a fit saved for the 1.3 ms that ``numpy.fft``'s import costs a
    process once."""

    def __init__(self, y, rows: int, cols: int):
        self.y = np.asarray(y, float)[:rows + cols - 1]
        if len(self.y) < rows + cols - 1:
            raise ValueError(f"a {rows} x {cols} Hankel matrix needs {rows + cols - 1} samples, not {len(self.y)}")
        self.shape = (rows, cols)
        self.length = fast_length(rows + cols - 1)
        self.spectrum = np.fft.rfft(self.y, self.length)

    def _correlate(self, x, keep: int, offset: int) -> np.ndarray:
        """``sum_i y[i + j] x[i, c]`` for j = 0..keep-1 where x has ``offset + 1`` rows: shape (keep, m)."""
        flipped = np.ascontiguousarray(np.asarray(x, float).T[:, ::-1])   # rows for the FFT, one copy
        full = np.fft.irfft(self.spectrum * np.fft.rfft(flipped, self.length), self.length)
        return full[:, offset:offset + keep].T

    def times(self, x) -> np.ndarray:
        """``a @ x`` for x of shape (cols, m)."""
        return self._correlate(x, self.shape[0], self.shape[1] - 1)

    def t_times(self, x) -> np.ndarray:
        """``a.T @ x`` for x of shape (rows, m)."""
        return self._correlate(x, self.shape[1], self.shape[0] - 1)

    def dense(self) -> np.ndarray:
        """The matrix itself (a copy)."""
        return np.lib.stride_tricks.sliding_window_view(self.y, self.shape[1])[:self.shape[0]].copy()


def fast_length(n: int) -> int:
    """The least 2^a 3^b at or above ``n``: an FFT length pocketfft is quickest at (1536
    for the fit's 1500 samples: 0.27 ms a 32-column correlation, 2048: 0.64 ms, its
    arrays past the allocator's reuse)."""
    best = 1 << max(0, math.ceil(math.log2(max(n, 1))))
    three = 1
    while three < best:
        two = three << max(0, math.ceil(math.log2(n / three))) if n > three else three
        best = min(best, two)
        three *= 3
    return best


class Dense:
    """A matrix with ``Hankel``'s products, for ``leading_singular`` (copied once, C order)."""

    def __init__(self, a):
        self.a = np.ascontiguousarray(a, dtype=float)
        self.shape = self.a.shape

    def times(self, x) -> np.ndarray:
        return self.a @ x

    def t_times(self, x) -> np.ndarray:
        return self.a.T @ x

    def dense(self) -> np.ndarray:
        return self.a


def leading_singular(a, k: int, seed: int = 0) -> tuple:
    """The ``k`` largest singular values of ``a`` (descending) and their right singular
    vectors (rows), by a randomized range finder with one power iteration (Halko, Martinsson
    and Tropp, SIAM Review 53 (2011), algorithms 4.4 and 5.1), seeded so that a result is
    reproducible; the full SVD when ``k`` is not well below the smaller dimension. ``a``: a
    ``Hankel`` (its products by FFT), or any 2-D array (``Dense``).

    A free response of m modes has a Hankel matrix of numerical rank 2m, so with k above
    2m the leading singular vectors are those of the full SVD to rounding. On the built-in
    scenarios the fitted frequencies, damping ratios and shares agreed with the full SVD's
    to 2e-12 relative for the linear loops, and for the experiments (whose dead band leaves
    more significant singular values than are kept) to about 1e-5 on the modes of 5 % share
    or more (``gaussian``'s matrix: 7e-6 sdof-experiment, 1.3e-5 mdof-experiment; numpy's
    generator gave 1.5e-5 and 1.2e-5), at a fifth to a tenth of the cost; measured with
    dense products, which the ``Hankel`` products change by at most 1.1e-10 relative on
    the modes of 5 % share or more of the five scenarios that fit a free decay."""
    if not isinstance(a, (Hankel, Dense)):
        a = Dense(a)
    if 2 * k >= min(a.shape):
        _, sing, vh = np.linalg.svd(a.dense(), full_matrices=False)
        return sing, vh
    q = np.linalg.qr(a.times(_test_matrix(a.shape[1], k, seed)))[0]
    q = np.linalg.qr(a.times(np.linalg.qr(a.t_times(q))[0]))[0]     # one power iteration, re-orthonormalised
    _, sing, vh = np.linalg.svd(a.t_times(q).T, full_matrices=False)
    return sing, vh


@functools.lru_cache(maxsize=8)
def _test_matrix(n: int, k: int, seed: int) -> np.ndarray:
    """``gaussian((n, k), seed)``, made once per shape (a sweep's points fit responses of one
    length: 0.6 ms a point), read-only."""
    g = gaussian((n, k), seed)
    g.flags.writeable = False
    return g


def gaussian(shape: tuple, seed: int = 0) -> np.ndarray:
    """Standard normal numbers, reproducible from ``seed``: SplitMix64 (Steele, Lea and
    Flood, OOPSLA 2014) from a state mixed from ``seed``, two 53-bit uniforms to each
    normal by the Box-Muller transform. Vectorised, without ``numpy.random`` (its import is 10 ms of a
    run's time to answer)."""
    count = int(np.prod(shape))
    with np.errstate(over="ignore"):
        start = _mix(np.array([seed], dtype=np.uint64))[0]                 # seeds far apart in the sequence
        z = _mix(start + (np.arange(1, 2 * count + 1, dtype=np.uint64) * np.uint64(0x9E3779B97F4A7C15)))
    u = ((z >> np.uint64(11)).astype(float) + 0.5) * 2.0 ** -53          # in (0, 1]: log(u) finite
    return (np.sqrt(-2.0 * np.log(u[:count])) * np.cos(2.0 * math.pi * u[count:])).reshape(shape)


def _mix(z):
    """SplitMix64's output function of 64-bit states (uint64 array)."""
    with np.errstate(over="ignore"):
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        return z ^ (z >> np.uint64(31))
