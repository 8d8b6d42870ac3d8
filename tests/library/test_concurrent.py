"""The library under concurrent writers: parallel ``db add`` processes (and a build beside
them) lose nothing, and the lock file cannot be turned against its owner."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from brdf_usd.errors import OutputError
from brdf_usd.files import sha256_file
from brdf_usd.library.build import add_files
from brdf_usd.usd.library import Library, lock_path

#: Each worker reads the library, says it is ready, waits for "go", then adds its materials,
#: so every worker has read the library before any writes it (the lost update's window).
WORKER = textwrap.dedent("""
    import sys, time
    from pathlib import Path
    from brdf_usd.library.build import add_files
    from brdf_usd.usd.library import Library
    library, me, go, *pairs = sys.argv[1:]
    if Path(library).exists():
        Library.open(library)
    Path(library).with_name(f"ready-{me}").touch()
    while not Path(go).exists():
        time.sleep(0.01)
    add_files(library, pairs[1::2], names=pairs[::2], bar=False)
""")


@pytest.fixture(scope="module")
def tables(tmp_path_factory) -> list[Path]:
    from brdf_usd.measured.synthetic import synthetic_merl

    folder = tmp_path_factory.mktemp("src")
    return [synthetic_merl(seed=i, preset=p)[0].save(folder / f"{p}.binary")
            for i, p in enumerate(("gold", "red_plastic", "blue_satin"))]


def _check_all_there(library: Path, expected: dict[str, Path]) -> None:
    lib = Library.open(library)
    assert lib.names == sorted(expected)
    for name, src in expected.items():
        e = lib.entry(name)
        assert e.file == src.resolve()
        assert e.sha256 == sha256_file(src) == e.fit("ggx").sha256


@pytest.mark.slow  # over 30 s on the shared machine (durations run)
def test_parallel_processes_adding_materials_lose_none(tables, tmp_path):
    library, go = tmp_path / "library.usda", tmp_path / "go"
    expected = {f"m{w}": tables[w] for w in range(3)}
    procs = [subprocess.Popen([sys.executable, "-c", WORKER, str(library), str(w), str(go),
                               f"m{w}", str(tables[w])], stderr=subprocess.PIPE, text=True)
             for w in range(3)]
    try:
        deadline = time.monotonic() + 120
        while not all((tmp_path / f"ready-{w}").exists() for w in range(3)):
            assert time.monotonic() < deadline and all(p.poll() is None for p in procs), \
                [p.communicate()[1] for p in procs if p.poll() is not None]
            time.sleep(0.02)
        go.touch()  # all have read the (absent) library: without the lock, all but one is lost
        for p in procs:
            assert p.wait(180) == 0, p.communicate()[1]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
            p.communicate()
    _check_all_there(library, expected)


@pytest.mark.slow  # over 30 s on the shared machine (durations run)
def test_two_db_adds_and_a_build_at_once_all_exit_0_and_every_material_is_listed(tables,
                                                                                 tmp_path):
    folder = tmp_path / "built"
    folder.mkdir()
    os.link(tables[2], folder / "blue_satin.binary")
    library = tmp_path / "library.usda"
    run = [sys.executable, "-c", "from brdf_usd.cli import run; run()", "db"]
    procs = [subprocess.Popen([*run, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True)
             for args in (["add", library, tables[0], "--name", "a"],
                          ["add", "--library", library, tables[1], "--name", "b"],
                          ["build", folder, "-o", library, "--workers", "1"])]
    for p in procs:
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err
    _check_all_there(library, {"a": tables[0], "b": tables[1],
                               "blue_satin": folder / "blue_satin.binary"})


def test_an_add_writes_its_own_entry_only_keeping_every_other_entry_and_fit(tables, tmp_path):
    # a handle read before "b" was added is not written back by later adds: each write
    # re-reads the library under the lock (the processes above race for real)
    library = tmp_path / "library.usda"
    add_files(library, [tables[0]], names=["a"], bar=False)
    stale = Library.open(library)
    add_files(library, [tables[1]], names=["b"], bar=False)
    assert "b" not in stale.entries
    add_files(library, [tables[0]], ["ashikhmin_shirley"], names=["a"], bar=False)
    lib = Library.open(library)
    assert lib.names == ["a", "b"] and sorted(lib.entry("a").fits) == ["ashikhmin_shirley",
                                                                      "ggx"]


def test_a_link_planted_as_the_lock_file_is_refused_and_its_target_untouched(tables, tmp_path,
                                                                            capsys):
    from brdf_usd.cli import main

    library = tmp_path / "library.usda"
    add_files(library, [tables[0]], names=["a"], bar=False)
    text = library.read_text()
    precious = tmp_path / "precious"
    precious.write_text("keep me\n")
    lock = lock_path(library)
    lock.unlink(missing_ok=True)
    lock.symlink_to(precious)
    with pytest.raises(OutputError, match="symbolic link"):
        add_files(library, [tables[1]], names=["b"], bar=False)
    assert main(["db", "add", str(library), str(tables[1])]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("usdbrdf: error:") and lock.name in err[0]
    assert precious.read_text() == "keep me\n" and library.read_text() == text
    # a hard link to another file is refused the same way
    lock.unlink()
    os.link(precious, lock)
    with pytest.raises(OutputError, match="one link"):
        add_files(library, [tables[1]], names=["b"], bar=False)
    assert precious.read_text() == "keep me\n" and Library.open(library).names == ["a"]
