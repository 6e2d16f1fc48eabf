"""Running a sweep's points: in this process, in worker processes, or on a Dask cluster.

Each point is one co-simulation (``run_point``), which never raises: a run that fails is a
row with its message. Worker processes (``pool.run_in_pool``) ignore Ctrl-C; the parent
checks ``interrupts`` between results and on a stop ends the runs in progress. On Dask each
task is one co-simulation and the FMUs are shipped to the workers once (their bytes, cached
by content on each worker).
"""
from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
import threading
import time
from pathlib import Path

from ..cosim import interrupts
from ..cosim.errors import InputError
from ..cosim.timing import phase
from ..pipo.summary import theory_of
from .common import load_scenario, open_system, simulate
from .pool import run_in_pool

_ONE_AT_A_TIME = threading.Lock()   # pythonfmu FMUs share one interpreter: one co-simulation per process


def run_point(scenario: str, overrides: dict, key: str, fmu_dir: str | None = None, shipped=None) -> dict:
    """One co-simulation of a grid point: a row dict. Never raises for a bad run."""
    if shipped is not None:
        fmu_dir = _unpack_shipped(shipped)
    with _ONE_AT_A_TIME:
        if fmu_dir:
            os.environ["PIPO_COSIM_FMU_DIR"] = fmu_dir
        return _run_point(scenario, overrides, key)


def _run_point(scenario: str, overrides: dict, key: str) -> dict:
    from ..cosim.errors import PipoError
    row = {"point": key}
    t0 = time.perf_counter()
    try:
        result = _simulate_point(load_scenario(scenario, **overrides))
        s = result.summary
        row.update(status=s["status"], error=s.get("error") or "", damping_ratio=s["damping_ratio"],
                   modal_damping=(s.get("modal_fit") or {}).get("dominant_damping"), stable=s["stable"],
                   peak_abs=s["peak_abs"], loop_delay_s=s["loop_delay_s"], wall_time_s=s["wall_time_s"])
        th = s.get("theory") or {}
        delay = th.get("delay") or {}
        samp = th.get("sampled") or {}
        verdict = th.get("verdict") or {}
        row.update(theory_model=verdict.get("model"), theory_stable=verdict.get("stable"),
                   theory_damping=verdict.get("least_damping"),
                   continuous_stable=(th.get("continuous") or th).get("stable"),
                   continuous_delay_margin_s=delay.get("margin_s"),
                   theory_delay_damping=delay.get("least_damping_at_loop_delay") if delay else
                   _least(th.get("closed_loop_modes")),
                   sampled_stable=samp.get("stable"), sampled_radius=samp.get("spectral_radius"),
                   sampled_damping=samp.get("least_damping"), latency_s=samp.get("latency_s"))
    except KeyboardInterrupt:
        row.update(status="interrupted", error="interrupted")
    except PipoError as exc:
        row.update(status="failed", error=str(exc), wall_time_s=time.perf_counter() - t0)
    except Exception as exc:   # a bug or a crashed FMU: a row, never a lost sweep
        row.update(status="failed", error=f"{type(exc).__name__}: {exc}", wall_time_s=time.perf_counter() - t0)
    return row


def _simulate_point(scn):
    """A point's run, without the reference, with the theory its row shows (the margins
    left out: ``theory_of(margins=False)``), its FMUs kept extracted for the next point."""
    with phase("setup"):
        system = open_system(scn, build=False, keep=True)
    try:
        return simulate(scn, build=False, reference=False, system=system, theory=theory_of(system, margins=False))
    finally:
        with phase("setup"):
            system.close()


def _least(modes):
    """The least damping of the continuous loop's roots, real ones too (a growing one: -1),
    as ``least_damping_at_loop_delay`` counts them: the column's value where the delay
    analysis was not made (a loop unstable without delay)."""
    vals = [m["damping_ratio"] for m in modes or []]
    return min(vals) if vals else None


def _unpack_shipped(shipped: dict) -> str:
    """Write shipped FMU bytes {name: bytes} once per content into a worker-local folder
    (``shipped_folder``; removed at the sweep's end, ``remove_shipped``)."""
    folder = shipped_folder(shipped_digest(shipped))
    if not folder.is_dir():
        part = Path(tempfile.mkdtemp(prefix="pipo-cosim-fmus-", dir=tempfile.gettempdir()))
        for name, data in shipped.items():
            (part / name).write_bytes(data)
        try:
            os.replace(part, folder)
        except OSError:    # another task on this worker got there first
            shutil.rmtree(part, ignore_errors=True)
    return str(folder)


def shipped_digest(shipped: dict) -> str:
    """The content digest that names the shipped FMUs' folder on every worker."""
    return hashlib.sha256(b"".join(shipped[n] for n in sorted(shipped))).hexdigest()[:16]


def shipped_folder(digest: str) -> Path:
    """Where a worker keeps the shipped FMUs of ``digest`` (its temporary folder)."""
    return Path(tempfile.gettempdir()) / f"pipo-cosim-fmus-{digest}"


def remove_shipped(digest: str) -> None:
    """A worker's copy of the shipped FMUs, removed (run on every worker as a sweep ends: a
    loaded FMU has its own extracted copy, so a run still ending is not disturbed)."""
    shutil.rmtree(shipped_folder(digest), ignore_errors=True)


def execute(scenario: str, jobs: list, workers: int, scheduler: str | None, fmus: Path, finish) -> None:
    """Run every ``(key, values, overrides)`` of ``jobs``; ``finish(key, values, row)`` as each
    ends. Raises KeyboardInterrupt on a stop request, with the runs in progress ended."""
    if scheduler:
        _run_dask(scenario, jobs, scheduler, fmus, finish)
    elif workers <= 1:
        for key, values, ov in jobs:
            interrupts.check()
            finish(key, values, run_point(scenario, ov, key, str(fmus)))
            interrupts.check()
    else:
        tasks = [((key, values), run_point, (scenario, ov, key, str(fmus))) for key, values, ov in jobs]
        run_in_pool(tasks, workers, lambda tag, row: finish(*tag, row),
                    lambda tag, exc: {"point": tag[0], "status": "failed",
                                      "error": f"worker died: {type(exc).__name__}: {exc}"})


def check_scheduler(scheduler: str) -> None:
    """An InputError where ``--scheduler`` is not a Dask scheduler's address (before anything
    runs), or dask's distributed package is missing."""
    try:
        from distributed.comm import parse_address, parse_host_port
    except ImportError:
        raise InputError("--scheduler needs dask's distributed package: pip install 'pipo-cosim[dask]'") from None
    try:
        scheme, location = parse_address(scheduler)
        if scheme in ("tcp", "tls", "ws", "wss", "ucx"):
            parse_host_port(location)
    except (ValueError, TypeError) as exc:
        raise InputError(f"--scheduler {scheduler}: not a scheduler's address, tcp://HOST:PORT ({exc})") from None


def _run_dask(scenario, jobs, scheduler, fmus, finish) -> None:
    try:
        from distributed import Client
    except ImportError:
        raise InputError("--scheduler needs dask's distributed package: pip install 'pipo-cosim[dask]'") from None
    shipped = {p.name: p.read_bytes() for p in sorted(Path(fmus).glob("*.fmu"))}
    try:
        client = Client(scheduler, timeout=30)
    except (OSError, TimeoutError, ValueError) as exc:
        raise InputError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
    futures = {}
    try:
        shipped_future = client.scatter(shipped, broadcast=True)
        for key, values, ov in jobs:
            fut = client.submit(run_point, scenario, ov, key, None, shipped_future,
                                key=f"pipo-{hashlib.sha1(key.encode()).hexdigest()}", pure=False)
            futures[fut] = (key, values)
        pending = list(futures)
        while pending:
            done = [f for f in pending if f.done()]
            pending = [f for f in pending if not f.done()]
            for fut in done:
                key, values = futures[fut]
                try:
                    row = fut.result()
                except Exception as exc:
                    row = {"point": key, "status": "failed", "error": f"worker failed: {type(exc).__name__}: {exc}"}
                finish(key, values, row)
            interrupts.check()
            if pending and not done:
                time.sleep(0.1)
    except BaseException:
        client.cancel(list(futures))      # stop what the cluster has not finished
        raise
    finally:
        try:
            client.run(remove_shipped, shipped_digest(shipped))
        except Exception:       # a worker gone: its temporary folder is its own to clear
            pass
        client.close()
