"""FMUs and SSP archives extracted once for every process (``cosim.extracted``): one folder
per file and content, left by ``close``, made whole or not at all, shared by racing
processes, pruned when old, and a temporary folder of the process's own when the cache is
off or cannot be written."""
from __future__ import annotations

import os
import shutil
import time
import zipfile
from pathlib import Path

import pytest

from orchestrator.cosim import extracted, fmi2, fmu_access
from orchestrator.cosim.errors import InputError
from orchestrator.cosim.fmu_access import open_fmu


@pytest.fixture
def cache(tmp_path, monkeypatch):
    folder = tmp_path / "cache"
    monkeypatch.setenv("PIPO_COSIM_CACHE", str(folder))
    monkeypatch.setenv("PIPO_COSIM_FMU_CACHE", "on")
    return folder / "extracted-fmus"


def _binary(loaded) -> Path:
    return Path(fmi2.library_path(loaded.unzip_dir, loaded.model_identifier))


def test_an_fmu_is_extracted_once_per_file_and_content_and_left_by_close(fmu_paths, cache, tmp_path):
    path = fmu_paths["IdealActuator"]
    first = open_fmu(path)
    assert first.shared and Path(first.unzip_dir).parent == cache and _binary(first).is_file()
    first.close()
    again = open_fmu(path)
    assert again.unzip_dir == first.unzip_dir and _binary(again).is_file()      # close left it
    copy = tmp_path / "copy" / path.name
    copy.parent.mkdir()
    shutil.copy2(path, copy)
    copied = open_fmu(copy).unzip_dir
    assert copied != first.unzip_dir                           # another file: a library of its own
    changed = tmp_path / "changed.fmu"
    with zipfile.ZipFile(path) as zin, zipfile.ZipFile(changed, "w") as zout:
        for item in zin.infolist():
            zout.writestr(item, zin.read(item))
        zout.writestr("documentation/note.txt", "changed")
    shutil.copy2(changed, copy)
    assert open_fmu(copy).unzip_dir not in (first.unzip_dir, copied)
    assert sorted(p.name.startswith(".") for p in cache.iterdir()) == [False, False, False]   # no temporary left


def test_off_or_unwritable_the_fmu_is_extracted_for_this_process_and_removed(fmu_paths, cache, tmp_path,
                                                                              monkeypatch):
    monkeypatch.setenv("PIPO_COSIM_FMU_CACHE", "off")
    own = open_fmu(fmu_paths["IdealActuator"])
    assert not own.shared and _binary(own).is_file() and not cache.exists()
    own.close()
    assert not Path(own.unzip_dir).exists()
    monkeypatch.setenv("PIPO_COSIM_FMU_CACHE", "on")
    blocked = tmp_path / "a-file"
    blocked.write_text("not a folder")
    monkeypatch.setenv("PIPO_COSIM_CACHE", str(blocked))        # its folders cannot be made
    own = open_fmu(fmu_paths["IdealActuator"])
    assert not own.shared and _binary(own).is_file()
    own.close()
    assert not Path(own.unzip_dir).exists()


def test_a_refused_archive_leaves_nothing_in_the_cache(fmu_paths, cache, tmp_path):
    from test_faults import broken_fmus
    for name, (expected, path) in broken_fmus(fmu_paths, tmp_path / "corpus").items():
        with pytest.raises(InputError, match=expected):
            open_fmu(path)
    assert not cache.exists() or list(cache.iterdir()) == []


def test_two_processes_extracting_at_once_share_the_first_folder(fmu_paths, cache, monkeypatch):
    """The other process's rename lands between this one's extraction and its own rename:
    its folder is used, this one's copy removed."""
    path = fmu_paths["IdealActuator"]
    with zipfile.ZipFile(path) as zf:
        final = cache / extracted.zip_key(path, zf)
    real = fmu_access.safe_extract

    def racing(zf, dest, where):
        real(zf, dest, where)
        if not final.exists():
            shutil.copytree(dest, final)
            (final / "theirs").write_text("")
    monkeypatch.setattr(fmu_access, "safe_extract", racing)
    loaded = open_fmu(path)
    assert Path(loaded.unzip_dir) == final and (final / "theirs").is_file()
    assert [p.name for p in cache.iterdir()] == [final.name]


def test_an_incomplete_folder_is_extracted_again(fmu_paths, cache):
    path = fmu_paths["IdealActuator"]
    loaded = open_fmu(path)
    _binary(loaded).unlink()                                   # damaged by hand
    again = open_fmu(path)
    assert again.unzip_dir == loaded.unzip_dir and _binary(again).is_file()


def test_folders_beyond_keep_are_removed_when_unused_for_a_day(fmu_paths, cache):
    cache.mkdir(parents=True)
    old = time.time() - 2 * extracted.IDLE_S
    for k in range(extracted.KEEP + 5):
        folder = cache / f"old{k:03d}"
        folder.mkdir()
        os.utime(folder, (old + k, old + k))
    recent = cache / "recent"
    recent.mkdir()                                             # in use: kept whatever the count
    loaded = open_fmu(fmu_paths["IdealActuator"])
    names = {p.name for p in cache.iterdir()}
    assert Path(loaded.unzip_dir).name in names and "recent" in names
    assert len(names) == extracted.KEEP                        # the KEEP - 1 most recent others, and this one
    assert {f"old{k:03d}" for k in range(7)}.isdisjoint(names) # the oldest went
    assert f"old{extracted.KEEP + 4:03d}" in names


def test_the_cache_folder_is_the_environments(monkeypatch, tmp_path):
    monkeypatch.setenv("PIPO_COSIM_CACHE", str(tmp_path / "c"))
    assert extracted.cache_root() == tmp_path / "c"
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("PIPO_COSIM_CACHE", "relative")
    assert extracted.cache_root() == tmp_path / "relative"      # absolute: FMU folders stay valid after a chdir
    monkeypatch.delenv("PIPO_COSIM_CACHE")
    assert extracted.cache_root() == Path.home() / ".cache" / "pipo-cosim"


def test_a_cache_hit_of_a_kept_fmu_touches_its_folder(fmu_paths, cache):
    """``FmuCache`` (a sweep worker's) marks the folder as used at each point, so that
    another process's pruning counts it as in use."""
    kept = fmu_access.FmuCache()
    try:
        first = kept.open(fmu_paths["IdealActuator"])
        os.utime(first.unzip_dir, (1, 1))
        assert kept.open(fmu_paths["IdealActuator"]) is first
        assert time.time() - os.stat(first.unzip_dir).st_mtime < 60
    finally:
        kept.clear()
    assert Path(first.unzip_dir).is_dir()                       # the cache's: left for other processes


def test_a_folder_is_removed_whole_and_temporaries_of_a_killed_process_go(fmu_paths, cache, monkeypatch):
    """Pruning renames a folder out of place before removing it (an interrupted removal
    leaves no folder that looks complete), and removes temporary folders older than
    ``STALE_S``, never a fresh one (a process extracting now)."""
    cache.mkdir(parents=True)
    old = time.time() - 2 * extracted.IDLE_S
    for k in range(extracted.KEEP + 1):
        folder = cache / f"old{k:03d}"
        (folder / "binaries").mkdir(parents=True)
        os.utime(folder, (old + k, old + k))
    stale, fresh = cache / ".dead-extraction", cache / ".live-extraction"
    stale.mkdir()
    fresh.mkdir()
    os.utime(stale, (old, old))
    renamed = []
    real = os.replace

    def watching(src, dst):
        renamed.append((Path(src).name, Path(dst).name))
        return real(src, dst)
    monkeypatch.setattr(extracted.os, "replace", watching)
    loaded = open_fmu(fmu_paths["IdealActuator"])
    names = {p.name for p in cache.iterdir()}
    assert "old000" not in names and ("old000", f".old000-removed-{os.getpid()}") in renamed
    assert ".dead-extraction" not in names and ".live-extraction" in names
    assert Path(loaded.unzip_dir).name in names


def test_a_full_disk_while_extracting_falls_back_to_a_folder_of_the_process(fmu_paths, cache, monkeypatch):
    real = fmu_access.safe_extract
    calls = []

    def full(zf, dest, where):
        calls.append(dest)
        if len(calls) == 1:                                    # the cache's attempt
            raise OSError(28, "No space left on device")
        return real(zf, dest, where)
    monkeypatch.setattr(fmu_access, "safe_extract", full)
    loaded = open_fmu(fmu_paths["IdealActuator"])
    assert not loaded.shared and _binary(loaded).is_file() and len(calls) == 2
    assert [p.name for p in cache.iterdir()] == []              # its temporary removed
    loaded.close()
    assert not Path(loaded.unzip_dir).exists()
