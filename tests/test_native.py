"""The master's compiled helpers (orchestrator/cosim/_native.c) against their pure-Python
twins: results.csv's "%.17g" formatting, character for character (the reference is
Python's own "%" operator), on values chosen to reach every branch of the exact integer
path and its fallback."""
import os

import numpy as np
import pytest

from orchestrator.cosim import native, results

REQUIRED = os.environ.get("PIPO_COSIM_REQUIRE_NATIVE") == "1"   # set by .ci/run: the extension must be built

compiled = pytest.mark.skipif(native.csv_text is None and not REQUIRED,
                              reason=native.describe())


def percent(rows) -> str:
    """Python's own "%.17g" of every value, rows joined by commas and newlines."""
    rows = np.asarray(rows)
    line = ",".join(["%.17g"] * rows.shape[1]) + "\n"
    return "".join(line % tuple(r) for r in rows.tolist())


def near(value: float, ulps: int = 40) -> list:
    """``value`` and its ``ulps`` neighbours on each side."""
    up, down = [value], [value]
    for _ in range(ulps):
        up.append(float(np.nextafter(up[-1], np.inf)))
        down.append(float(np.nextafter(down[-1], -np.inf)))
    return up + down[1:]


def cases():
    rng = np.random.default_rng(20261213)
    bits = rng.integers(0, 2 ** 64 - 1, size=(50000, 4), dtype=np.uint64, endpoint=True)
    edges = [v for j in range(-25, 25) for base in (1.0, 9.9999999999999995, 5.0, 2.5)
             for v in near(base * 10.0 ** j)]
    odd = rng.integers(2 ** 52, 2 ** 53, 40000) | 1          # m / 2^j: exact decimals ending in 5 (ties)
    # every binary exponent from below 1e-16 to above 2^52, both ends of each mantissa range
    # among them: the exact path's first guess of the decimal exponent comes from the binary one
    exponents = np.arange(-56, 55)
    mantissa = rng.integers(0, 2 ** 52, (len(exponents), 400), dtype=np.uint64)
    mantissa[:, 0], mantissa[:, 1] = 0, 2 ** 52 - 1
    binades = (((exponents + 1023).astype(np.uint64)[:, None] << np.uint64(52)) | mantissa).view(np.float64)
    return {
        "every bit pattern": bits.view(np.float64),
        "magnitudes 1e-20 to 1e20": rng.uniform(-1, 1, (50000, 4)) * 10.0 ** rng.integers(-20, 21, (50000, 4)),
        "powers of ten and their neighbours": np.array(edges + [-v for v in edges]).reshape(-1, 1),
        "every binade of the exact path": binades.reshape(-1, 4),
        "ties to even": np.concatenate([(odd * 2.0 ** -j).reshape(-1, 4) for j in range(1, 64, 3)]),
        "special values": np.array([[0.0, -0.0, np.inf, -np.inf, -np.nan, np.nan, 5e-324, -2.2250738585072014e-308,
                                     2.0 ** 52, 2.0 ** 52 - 0.5, 1e16, 1e17, 1e-16, 1e-4, 9.999999999999999e-5,
                                     1000000000000000.25, 1.7976931348623157e308, 0.1]]),
    }


@compiled
@pytest.mark.parametrize("name", list(cases()))
def test_compiled_csv_is_pythons_percent_format(name):
    rows = np.ascontiguousarray(cases()[name])
    assert native.csv_text(rows) == percent(rows)


@compiled
def test_compiled_csv_refuses_what_it_cannot_read():
    for bad in (np.zeros(3), np.zeros((2, 2), np.float32), np.zeros((4, 4))[:, ::2]):
        with pytest.raises((TypeError, ValueError, BufferError)):
            native.csv_text(bad)
    assert native.csv_text(np.zeros((0, 3))) == ""


def test_results_csv_is_the_same_file_either_way(tmp_path, monkeypatch):
    """write_csv with the compiled formatting and with the pure-Python one (and the
    helper-less split either way) writes the same bytes."""
    rng = np.random.default_rng(7)
    t = np.arange(5000) * 1e-3
    signals = {"a.x": rng.normal(size=5000) * 1e-3, "a.v": np.zeros(5000), "b.u": rng.normal(size=5000)}
    signals["b.copy"] = signals["a.x"].copy()
    results.write_csv(tmp_path / "one.csv", t, signals)
    monkeypatch.setattr(native, "csv_text", None)
    results.write_csv(tmp_path / "two.csv", t, signals)
    assert (tmp_path / "one.csv").read_bytes() == (tmp_path / "two.csv").read_bytes()
    assert np.array_equal(np.loadtxt(tmp_path / "two.csv", delimiter=",", skiprows=1)[:, 1], signals["a.x"])


def test_the_extension_is_built_where_required():
    if REQUIRED:
        assert native.csv_text is not None, "PIPO_COSIM_REQUIRE_NATIVE=1 but orchestrator.cosim._native is missing"
    assert native.describe().startswith("compiled helpers")
