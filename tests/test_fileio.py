"""knitcap.fileio: outputs never destroy inputs, the format follows the suffix, '-' is stdout for
text formats, unwritable paths are refused before any work, and writes are atomic."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import unprivileged

from knitcap.errors import KnitcapError
from knitcap.fileio import (
    Format,
    check_distinct,
    input_file,
    output_dir,
    output_target,
    store_files,
    write_bytes_atomic,
)

TABLE = (
    Format("csv", (".csv",)),
    Format("json", (".json",)),
    Format("parquet", (".parquet", ".pq"), binary=True),
)
PNG = (Format("png", (".png",), binary=True),)


def _refused(match: str, **kw: object) -> None:
    with pytest.raises(KnitcapError, match=match):
        output_target(**kw)  # type: ignore[arg-type]


def test_same_file_as_an_input_in_every_disguise(tmp_path: Path) -> None:
    db = tmp_path / "s.sqlite"
    db.write_bytes(b"store")
    (tmp_path / "link.csv").symlink_to(db)
    os.link(db, tmp_path / "hard.csv")
    inputs = {"--db": store_files(db)}
    for out in (
        db,
        tmp_path / "link.csv",
        tmp_path / "hard.csv",
        tmp_path / "s.sqlite-wal",
        tmp_path / "./s.sqlite",
    ):
        _refused("same file as the input --db", path=out, formats=TABLE, fmt="csv", inputs=inputs)
    # a relative spelling of the same path, from another working folder
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        _refused("same file", path="s.sqlite", formats=TABLE, fmt="csv", inputs={"--db": [str(db)]})
    finally:
        os.chdir(cwd)
    assert db.read_bytes() == b"store"
    # another name is fine, and None inputs are skipped
    t = output_target(tmp_path / "r.csv", formats=TABLE, inputs={"--db": store_files(db), "--head": None})
    assert t.format == "csv" and t.path == tmp_path / "r.csv"


def test_format_follows_the_suffix_or_a_mismatch_is_refused(tmp_path: Path) -> None:
    assert output_target(tmp_path / "x.parquet", formats=TABLE).format == "parquet"
    assert output_target(tmp_path / "x.PQ", formats=TABLE).format == "parquet"
    assert output_target(tmp_path / "x.json", formats=TABLE, fmt="json").format == "json"
    assert output_target(tmp_path / "noext", formats=TABLE, default="csv").format == "csv"
    assert output_target(tmp_path / "x.txt", formats=TABLE, fmt="csv").format == "csv"  # a neutral suffix
    _refused("does not match", path=tmp_path / "x.parquet", formats=TABLE, fmt="json")
    _refused("does not match", path=tmp_path / "x.png", formats=TABLE, fmt="csv")  # another program's format
    _refused("cannot tell the format", path=tmp_path / "x.txt", formats=TABLE)
    _refused("cannot tell the format", path=tmp_path / "p.txt", formats=PNG)
    _refused("unknown --format 'xls'", path=tmp_path / "x.csv", formats=TABLE, fmt="xls")
    # two formats of one suffix: the first by the suffix, the other by --format only
    traj = (Format("json", (".json",)), Format("ros", (".json",)), Format("npz", (".npz",), binary=True))
    assert output_target(tmp_path / "t.json", formats=traj).format == "json"
    assert output_target(tmp_path / "t.json", formats=traj, fmt="ros").format == "ros"
    _refused("does not match", path=tmp_path / "t.npz", formats=traj, fmt="ros")


def test_dash_is_stdout_for_text_only(tmp_path: Path, capfdbinary: pytest.CaptureFixture[bytes]) -> None:
    t = output_target("-", formats=TABLE, default="csv")
    assert t.is_stdout and t.format == "csv" and t.display == "standard output"
    t.write_text("a,b\n")
    assert capfdbinary.readouterr().out == b"a,b\n"
    assert not Path("-").exists()
    _refused("binary format", path="-", formats=TABLE, fmt="parquet")
    _refused("binary format", path="-", formats=PNG, default="png")
    _refused("needs --format", path="-", formats=TABLE)
    _refused("writes files only", path="-", formats=TABLE, fmt="csv", stdout=False)


def test_unwritable_paths_are_refused_and_nothing_is_created(tmp_path: Path) -> None:
    (tmp_path / "afile").write_text("x")
    (tmp_path / "adir").mkdir()
    before = sorted(p.name for p in tmp_path.iterdir())
    _refused("is a directory", path=tmp_path / "adir", formats=TABLE, fmt="csv")
    _refused("is a file, not a folder", path=tmp_path / "afile" / "x.csv", formats=TABLE)
    _refused("is a file, not a folder", path=tmp_path / "afile" / "deeper" / "x.csv", formats=TABLE)
    _refused("cannot write in /proc", path="/proc/knitcap-test/x.csv", formats=TABLE)
    _refused("cannot write in /proc", path="/proc/self/x.csv", formats=TABLE)
    _refused("is empty", path="", formats=TABLE, fmt="csv")
    # folders that do not exist yet are fine (created at write time), and nothing was made
    t = output_target(tmp_path / "new" / "sub" / "x.csv", formats=TABLE)
    assert sorted(p.name for p in tmp_path.iterdir()) == before
    t.write_text("ok\n")
    assert (tmp_path / "new" / "sub" / "x.csv").read_text() == "ok\n"


READ_ONLY_CHECK = """
import os, sys
from pathlib import Path
from knitcap.errors import KnitcapError
from knitcap.fileio import Format, output_target
t = Path(sys.argv[1])
for path, match in ((t / "ro" / "x.csv", "cannot write in"), (t / "locked.csv", "read-only")):
    try:
        output_target(path, formats=(Format("csv", (".csv",)),))
    except KnitcapError as exc:
        assert match in str(exc), exc
    else:
        raise SystemExit(f"{path} was not refused")
print("ok")
"""


def test_read_only_folder_and_file(tmp_path: Path) -> None:
    ro = tmp_path / "ro"
    ro.mkdir()
    (tmp_path / "locked.csv").write_text("keep")
    os.chmod(tmp_path / "locked.csv", 0o444)
    os.chmod(ro, 0o555)
    try:
        proc = subprocess.run(
            [*unprivileged.prefix(), sys.executable, "-c", READ_ONLY_CHECK, str(tmp_path)],
            capture_output=True,
            text=True,
            timeout=60,
        )
    finally:
        os.chmod(ro, 0o755)
    assert proc.returncode == 0 and proc.stdout.strip() == "ok", proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["locked.csv", "ro"] and not list(ro.iterdir())


def test_special_files_are_written_in_place() -> None:
    t = output_target("/dev/null", formats=TABLE, fmt="csv")
    t.write_bytes(b"discarded")
    with t.writing() as tmp:
        tmp.write_bytes(b"also discarded")
    assert Path("/dev/null").is_char_device()


def test_writing_is_atomic_and_cleans_up(tmp_path: Path) -> None:
    out = tmp_path / "p.png"
    out.write_bytes(b"old")
    t = output_target(out, formats=PNG)
    with pytest.raises(RuntimeError), t.writing() as tmp:
        assert tmp.parent == tmp_path and tmp.suffix == ".png"
        tmp.write_bytes(b"half")
        raise RuntimeError("the library failed")
    assert out.read_bytes() == b"old" and sorted(tmp_path.iterdir()) == [out]
    with t.writing() as tmp:
        tmp.write_bytes(b"new")
    assert out.read_bytes() == b"new" and sorted(tmp_path.iterdir()) == [out]
    assert oct(out.stat().st_mode & 0o777) == "0o644"
    # a symlinked output keeps its link and replaces its target
    target = tmp_path / "real.png"
    target.write_bytes(b"t")
    (tmp_path / "link.png").symlink_to(target)
    write_bytes_atomic(b"through", tmp_path / "link.png")
    assert (tmp_path / "link.png").is_symlink() and target.read_bytes() == b"through"


def test_distinct_outputs_and_output_dirs(tmp_path: Path) -> None:
    a = output_target(tmp_path / "x.png", formats=PNG, option="--plot")
    b = output_target(tmp_path / "x.png", formats=PNG, option="--out")
    with pytest.raises(KnitcapError, match="--plot and --out are both"):
        check_distinct(a, None, b)
    check_distinct(a, output_target(tmp_path / "y.png", formats=PNG))
    (tmp_path / "afile").write_text("x")
    assert output_dir(tmp_path / "results") == tmp_path / "results"
    assert not (tmp_path / "results").exists()
    with pytest.raises(KnitcapError, match="is a file, not a folder"):
        output_dir(tmp_path / "afile")
    with pytest.raises(KnitcapError, match="is a file, not a folder"):
        output_dir(tmp_path / "afile" / "sub")
    with pytest.raises(KnitcapError, match="cannot write in /proc"):
        output_dir("/proc/knitcap-test")


def test_input_file(tmp_path: Path) -> None:
    (tmp_path / "ok.json").write_text("{}")
    os.mkfifo(tmp_path / "fifo")
    assert input_file(tmp_path / "ok.json", option="--head") == tmp_path / "ok.json"
    for name, match in (("missing", "no such"), (".", "is a directory"), ("fifo", "not a regular file")):
        with pytest.raises(KnitcapError, match=match):
            input_file(tmp_path / name, option="--head")
