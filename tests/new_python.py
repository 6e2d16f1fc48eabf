"""Code run in a new interpreter, for the tests of what a process imports: a module loaded
by an earlier test in pytest's own process cannot hide or fake the answer."""
from __future__ import annotations

import subprocess
import sys


def last_line(code: str, timeout: float = 180.0) -> str:
    """The last line ``code`` prints, run by ``python -c`` (which must exit 0)."""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout.strip().splitlines()[-1]
