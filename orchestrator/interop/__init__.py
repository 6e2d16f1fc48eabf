"""Interop: SSP archives, other masters, and their cross-checks (see each module).

``READERS`` are the scenario readers by file suffix for ``pipo.study.read_document``; the
SSP reader's module (zip, XML, fractions) is imported when a file of that kind is read,
not by every command that reads scenarios.
"""
from __future__ import annotations


def read_ssp(path) -> dict:
    """``ssp.read_ssp``: a scenario document from an SSP archive or a SystemStructure.ssd."""
    from .ssp import read_ssp as read
    return read(path)


READERS = {".ssp": read_ssp, ".ssd": read_ssp}
