"""The material library under concurrent writers: parallel ``db add`` processes lose nothing,
and the lock file cannot be turned against its owner."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from brdf_usd.database import LOCK_NAME, Database
from brdf_usd.errors import OutputError
from brdf_usd.files import sha256_file

#: Each worker opens the database, says it is ready, waits for "go", then adds its materials,
#: so every worker has read the index before any writes it (the lost update's window).
WORKER = textwrap.dedent("""
    import sys, time
    from pathlib import Path
    from brdf_usd.database import Database
    folder, me, go, *pairs = sys.argv[1:]
    db = Database.open(folder, create=True)
    Path(folder, f"ready-{me}").touch()
    while not Path(go).exists():
        time.sleep(0.01)
    for name, path in zip(pairs[::2], pairs[1::2]):
        db.add(path, name=name)
""")


@pytest.fixture(scope="module")
def tables(tmp_path_factory) -> list[Path]:
    from brdf_usd.measured.synthetic import synthetic_merl

    folder = tmp_path_factory.mktemp("src")
    return [synthetic_merl(seed=i, preset=p)[0].save(folder / f"{p}.binary")
            for i, p in enumerate(("gold", "red_plastic"))]


def _check_all_there(folder: Path, expected: dict[str, Path]) -> None:
    index = json.loads((folder / "index.json").read_text())
    assert sorted(index["materials"]) == sorted(expected)
    db = Database.open(folder)
    for name, src in expected.items():
        rec = db.entry(name)
        assert rec["sha256"] == sha256_file(src) == sha256_file(folder / rec["file"])
        assert rec["fits"]["ggx"]["measured_sha256"] == rec["sha256"]


@pytest.mark.slow  # over 30 s on the shared machine (durations run)
def test_parallel_processes_adding_materials_lose_none(tables, tmp_path):
    folder, go = tmp_path / "lib", tmp_path / "go"
    workers, per = 3, 1
    expected = {f"m{w}_{i}": tables[(w + i) % len(tables)]
                for w in range(workers) for i in range(per)}
    procs = []
    for w in range(workers):
        pairs = [str(v) for i in range(per) for v in (f"m{w}_{i}", expected[f"m{w}_{i}"])]
        procs.append(subprocess.Popen([sys.executable, "-c", WORKER, str(folder), str(w),
                                       str(go), *pairs], stderr=subprocess.PIPE, text=True))
    try:
        deadline = time.monotonic() + 120
        while not all((folder / f"ready-{w}").exists() for w in range(workers)):
            assert time.monotonic() < deadline and all(p.poll() is None for p in procs), \
                [p.communicate()[1] for p in procs if p.poll() is not None]
            time.sleep(0.02)
        go.touch()  # all have read the (empty) index: without the lock, all but one add is lost
        for p in procs:
            assert p.wait(180) == 0, p.communicate()[1]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
            p.communicate()
    _check_all_there(folder, expected)


@pytest.mark.slow  # over 30 s on the shared machine (durations run)
def test_two_usdbrdf_db_add_at_once_both_exit_0_and_both_materials_are_listed(tables,
                                                                                tmp_path):
    exe = Path(sys.executable).with_name("usdbrdf")
    if not exe.exists():
        pytest.skip(f"{exe} is not installed")
    folder = tmp_path / "lib"
    procs = [subprocess.Popen([str(exe), "db", "add", str(folder), str(src), "--name", name],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for name, src in (("a", tables[0]), ("b", tables[1]))]
    for p in procs:
        _, err = p.communicate(timeout=180)
        assert p.returncode == 0, err
    _check_all_there(folder, {"a": tables[0], "b": tables[1]})


def test_two_open_handles_keep_each_others_changes(tables, tmp_path):
    # the interleaving of a lost update, in one process: both read the index, then both write
    folder = tmp_path / "lib"
    one = Database.open(folder, create=True)
    two = Database.open(folder, create=True)  # does not overwrite the index one made
    one.add(tables[0], name="a")
    two.add(tables[1], name="b")
    assert sorted(Database.open(folder).names) == ["a", "b"]
    # a fit stored later by a handle that read the index before "b" keeps "b"
    one.fit("a", "ashikhmin_shirley")
    assert Database.open(folder).models("a") == ["ashikhmin_shirley", "ggx"]
    assert "b" in Database.open(folder)
    two.remove("a")
    assert Database.open(folder).names == ["b"]
    one.add(tables[0], name="c")  # one's stale "a" is not written back
    assert Database.open(folder).names == ["b", "c"]


def test_a_link_planted_as_the_lock_file_is_refused_and_its_target_untouched(tables, tmp_path,
                                                                            capsys):
    from brdf_usd.cli import main

    folder = tmp_path / "lib"
    Database.open(folder, create=True)
    precious = tmp_path / "precious"
    precious.write_text("keep me\n")
    lock = folder / LOCK_NAME
    lock.unlink()
    lock.symlink_to(precious)
    with pytest.raises(OutputError, match="symbolic link"):
        Database.open(folder).add(tables[0], name="a")
    assert main(["db", "add", str(folder), str(tables[0])]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("usdbrdf: error:") and LOCK_NAME in err[0]
    assert precious.read_text() == "keep me\n" and Database.open(folder).names == []
    # a hard link to another file is refused the same way
    lock.unlink()
    os.link(precious, lock)
    with pytest.raises(OutputError, match="one link"):
        Database.open(folder).add(tables[0], name="a")
    assert precious.read_text() == "keep me\n"
