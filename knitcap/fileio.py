"""Files at the edges: atomic writes, and outputs that can never destroy a command's inputs.

Every command that writes a file checks it first with :func:`output_target` (one file) or
:func:`output_dir` (a folder), *before* it does any work, and writes through the returned target:

    target = output_target(out, formats=EXPORT_FORMATS, fmt=fmt, inputs={"--db": store_files(db)})
    ...                                   # the work
    target.write_bytes(data)              # or: with target.writing() as tmp: library_writer(tmp)

The check refuses, with one line that says what to change:

* an output that is the same file as one of the command's inputs (``os.path.samefile``: symlinks
  and hard links included; a session store's ``-wal``/``-shm``/``-journal`` side files included);
* a suffix that names another format than ``--format`` (``--format npz --out t.json``), or a
  suffix that names no format the command writes when no ``--format`` is given;
* ``-`` (standard output) for a binary format (text formats go to standard output);
* a path that cannot be written: an existing directory, a path under a file, a folder without
  write permission, a read-only file, a file system that refuses new files (``/proc``...). The
  check creates nothing: it probes the nearest existing folder with a temporary file it removes.

Writes go through a temporary file in the destination's folder, ``fsync`` and a rename, so a crash
or a full disk never leaves half a file behind and a failed command leaves no stray file. Special
files (``/dev/null``, a FIFO) are written in place.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import stat
import sys
import tempfile
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from knitcap.errors import KnitcapError

STDOUT = "-"
"""The path that means standard output."""

StrPath = str | os.PathLike[str]

# Suffixes that name a format, whichever command reads them: with an explicit --format, a suffix from
# this list that names another format is a mismatch; any other suffix (.txt, .dat, none) is neutral.
KNOWN_SUFFIXES = {
    ".csv": "csv",
    ".tsv": "tsv",
    ".json": "json",
    ".jsonl": "jsonl",
    ".parquet": "parquet",
    ".pq": "parquet",
    ".npz": "npz",
    ".npy": "npy",
    ".png": "png",
    ".pdf": "pdf",
    ".svg": "svg",
    ".jpg": "jpeg",
    ".jpeg": "jpeg",
    ".gif": "gif",
    ".mp4": "mp4",
    ".ply": "ply",
    ".pcd": "pcd",
    ".xyz": "xyz",
    ".obj": "obj",
    ".stl": "stl",
    ".glb": "glb",
    ".sqlite": "sqlite",
    ".sqlite3": "sqlite",
    ".db": "sqlite",
    ".html": "html",
    ".md": "markdown",
    ".yaml": "yaml",
    ".yml": "yaml",
    ".toml": "toml",
    ".zip": "zip",
    ".gz": "gzip",
}


# -- atomic writing -------------------------------------------------------------------------------
def _is_special(p: Path) -> bool:
    try:
        mode = p.stat().st_mode
    except OSError:
        return False
    return not stat.S_ISREG(mode) and not stat.S_ISDIR(mode)


def write_bytes_atomic(data: bytes, path: StrPath) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder and a rename.

    A symbolic link is followed (its target is replaced, the link kept); a special file
    (``/dev/null``, a FIFO) is written in place, as there is nothing to rename over.
    """
    p = Path(path)
    if p.is_symlink():
        p = p.resolve()
    if _is_special(p):
        with p.open("wb") as fh:
            fh.write(data)
        return
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    try:
        # mkstemp makes the file 0600; results are meant to be read by others (reading the umask
        # would need os.umask, which changes process-wide state under other threads' feet)
        os.fchmod(fd, 0o644)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_figure(fig: Any, path: StrPath, *, dpi: int = 110) -> Path:
    """Save a matplotlib figure atomically in the format its suffix names (PNG without one) and close
    it; returns the path. A crash never leaves half an image."""
    import matplotlib.pyplot as plt

    p = Path(path)
    buf = io.BytesIO()
    fig.savefig(buf, format=p.suffix.lstrip(".").lower() or "png", dpi=dpi)
    plt.close(fig)
    write_bytes_atomic(buf.getvalue(), p)
    return p


def write_json_atomic(data: Any, path: StrPath) -> None:
    """Write ``data`` as indented JSON (no NaN allowed) atomically."""
    text = json.dumps(data, indent=2, allow_nan=False) + "\n"
    write_bytes_atomic(text.encode("utf-8"), path)


# -- formats --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Format:
    """A file format a command writes: its name (the ``--format`` value), the suffixes that name
    it (the first is the canonical one) and whether it is binary (never to standard output)."""

    name: str
    suffixes: tuple[str, ...]
    binary: bool = False


FIGURE_FORMATS: tuple[Format, ...] = (
    Format("png", (".png",), binary=True),
    Format("svg", (".svg",)),
    Format("pdf", (".pdf",), binary=True),
)
"""What a ``--plot`` option writes (matplotlib chooses the backend from the suffix)."""


def _suffix_of(path: Path, formats: Sequence[Format]) -> tuple[str, Format | None]:
    """(the file's suffix, the format among ``formats`` it names or None): the longest matching
    suffix; between formats sharing one (json and ros as .json), the first listed."""
    name = path.name.lower()
    best: tuple[str, Format | None] = ("", None)
    for f in formats:
        for s in f.suffixes:
            if name.endswith(s.lower()) and len(s) > len(best[0]):
                best = (s.lower(), f)
    if best[1] is None:
        best = (path.suffix.lower(), None)
    return best


def _show(path: StrPath) -> str:
    return os.fsdecode(path) if str(path) != "" else "''"


# -- inputs ---------------------------------------------------------------------------------------
def store_files(db: StrPath) -> list[Path]:
    """A session store and its SQLite side files (``-wal``, ``-shm``, ``-journal``): writing any of
    them would damage the store, so all count as inputs of a command that reads it."""
    p = Path(db)
    return [p] + [Path(os.fsdecode(p) + s) for s in ("-wal", "-shm", "-journal")]


def _input_paths(inputs: Mapping[str, Any] | None) -> list[tuple[str, Path]]:
    out: list[tuple[str, Path]] = []
    for label, value in (inputs or {}).items():
        if value is None:
            continue
        values: Iterable[Any] = [value] if isinstance(value, (str, os.PathLike)) else value
        for v in values:
            if v is not None and str(v) not in ("", STDOUT):
                out.append((label, Path(v)))
    return out


def _same_file(a: Path, b: Path) -> bool:
    try:
        if os.path.samefile(a, b):
            return True
    except OSError:
        pass
    try:
        return a.resolve() == b.resolve()
    except (OSError, RuntimeError):
        return os.path.abspath(a) == os.path.abspath(b)


def input_file(path: StrPath, *, option: str, what: str = "file") -> Path:
    """An input that must be an existing, readable regular file: a missing file, a directory or a
    FIFO/device (whose reading could block for ever) is refused with one line."""
    p = Path(path)
    shown = _show(p)
    try:
        st = p.stat()
    except FileNotFoundError:
        raise KnitcapError(f"{option} {shown}: no such {what}") from None
    except OSError as exc:
        raise KnitcapError(f"{option} {shown}: cannot read it ({exc.strerror})") from None
    if stat.S_ISDIR(st.st_mode):
        raise KnitcapError(f"{option} {shown} is a directory; give the {what} itself")
    if not stat.S_ISREG(st.st_mode):
        raise KnitcapError(
            f"{option} {shown} is not a regular file (a FIFO, socket or device); give a {what}"
        )
    if not os.access(p, os.R_OK):
        raise KnitcapError(f"{option} {shown}: permission denied (cannot read it)")
    return p


def read_json(path: StrPath, *, what: str, hint: str = "", parse_constant: Any = None) -> Any:
    """The JSON content of the file ``path`` (a ``what``: "head file", "camera info"...); a missing,
    unreadable or malformed file is one line naming it (``hint`` is added to "not found")."""
    p = Path(path)
    try:
        return json.loads(p.read_text(encoding="utf-8"), parse_constant=parse_constant)
    except FileNotFoundError:
        raise KnitcapError(f"{what} not found: {p}{hint}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise KnitcapError(f"cannot read {what} {p}: {exc}") from None
    except json.JSONDecodeError as exc:
        raise KnitcapError(f"{p}: not valid JSON ({exc.msg} at line {exc.lineno})") from None


# -- writability ----------------------------------------------------------------------------------
def _nearest_existing(p: Path) -> Path:
    q = p.absolute().parent
    while not q.exists() and q != q.parent:
        q = q.parent
    return q


def _probe_folder(folder: Path, option: str, shown: str) -> None:
    """Create and remove a temporary file in ``folder``: the only honest test of writability
    (permissions, read-only mounts, /proc, quotas of zero...)."""
    if not folder.is_dir():
        raise KnitcapError(f"{option} {shown}: {_show(folder)} is a file, not a folder; choose another path")
    try:
        fd, tmp = tempfile.mkstemp(prefix=".knitcap-probe.", dir=folder)
    except OSError as exc:
        raise KnitcapError(
            f"{option} {shown}: cannot write in {_show(folder)} ({exc.strerror}); choose a writable folder"
        ) from None
    os.close(fd)
    with contextlib.suppress(OSError):
        os.unlink(tmp)


def check_writable_file(p: Path, option: str) -> None:
    """Refuse a file path that cannot be written (see the module docstring); creates nothing."""
    shown = _show(p)
    if str(p) in ("", "."):
        raise KnitcapError(f"{option} is empty; give a file name")
    target = p.resolve() if p.is_symlink() else p
    if target.is_dir():
        raise KnitcapError(f"{option} {shown} is a directory; give a file name (e.g. {shown}/NAME)")
    if target.exists():
        if _is_special(target):
            if not os.access(target, os.W_OK):
                raise KnitcapError(f"{option} {shown}: permission denied")
            return
        if not os.access(target, os.W_OK):
            raise KnitcapError(f"{option} {shown} is read-only; choose another name or make it writable")
        _probe_folder(target.absolute().parent, option, shown)
        return
    parent = _nearest_existing(target)
    _probe_folder(parent, option, shown)


def output_dir(path: StrPath, *, option: str = "--out", inputs: Mapping[str, Any] | None = None) -> Path:
    """A folder a command will write files into: an existing folder or one that can be created.
    Refuses a path that is a file (an input above all) or lies where nothing can be written.
    Creates nothing (the command creates it when it writes)."""
    p = Path(path)
    shown = _show(p)
    for label, inp in _input_paths(inputs):
        if p.exists() and _same_file(p, inp):
            raise KnitcapError(f"{option} {shown} is the input {label} {_show(inp)}; choose another folder")
    if p.exists() and not p.is_dir():
        raise KnitcapError(f"{option} {shown} is a file, not a folder; choose a folder name")
    if p.is_dir():
        _probe_folder(p, option, shown)
    else:
        _probe_folder(_nearest_existing(p), option, shown)
    return p


# -- output targets -------------------------------------------------------------------------------
@dataclass(frozen=True)
class OutputTarget:
    """A checked output (from :func:`output_target`): a file path, or standard output."""

    option: str
    path: Path | None
    format: str
    binary: bool

    @property
    def is_stdout(self) -> bool:
        return self.path is None

    @property
    def display(self) -> str:
        """How messages name it: the path, or "standard output"."""
        return "standard output" if self.path is None else _show(self.path)

    def write_bytes(self, data: bytes) -> None:
        """Write the whole output (atomically for a file); an OSError becomes one line."""
        if self.path is None:
            out = sys.stdout.buffer
            sys.stdout.flush()
            out.write(data)
            out.flush()
            return
        try:
            write_bytes_atomic(data, self.path)
        except OSError as exc:
            raise KnitcapError(f"cannot write {self.option} {self.display}: {exc.strerror or exc}") from None

    def write_text(self, text: str) -> None:
        """Write text (UTF-8)."""
        self.write_bytes(text.encode("utf-8"))

    @contextlib.contextmanager
    def writing(self) -> Iterator[Path]:
        """A temporary path (same folder, same suffix) for a library that writes by file name; on
        success it is renamed onto the target (or copied to standard output), on failure removed.

        ``with target.writing() as tmp: fig.savefig(tmp)``
        """
        suffix = self.path.suffix if self.path is not None and self.path.suffix else ""
        if self.path is None or _is_special(self.path):
            with tempfile.TemporaryDirectory(prefix="knitcap-out.") as d:
                tmp = Path(d) / f"output{suffix}"
                yield tmp
                self.write_bytes(tmp.read_bytes())
            return
        final = self.path.resolve() if self.path.is_symlink() else self.path
        try:
            final.parent.mkdir(parents=True, exist_ok=True)
            fd, name = tempfile.mkstemp(prefix=f".{final.name}.", suffix=f".tmp{suffix}", dir=final.parent)
            os.close(fd)
        except OSError as exc:
            raise KnitcapError(f"cannot write {self.option} {self.display}: {exc.strerror or exc}") from None
        tmp = Path(name)
        try:
            yield tmp
            with tmp.open("rb+") as fh:
                os.fsync(fh.fileno())
            os.chmod(tmp, 0o644)
            os.replace(tmp, final)
        except OSError as exc:
            raise KnitcapError(f"cannot write {self.option} {self.display}: {exc.strerror or exc}") from None
        finally:
            tmp.unlink(missing_ok=True)


def output_target(
    path: StrPath,
    *,
    formats: Sequence[Format],
    fmt: str | None = None,
    inputs: Mapping[str, Any] | None = None,
    option: str = "--out",
    default: str | None = None,
    stdout: bool = True,
) -> OutputTarget:
    """Check an output file before any work is done and return where and in which format to
    write it (module docstring).

    ``formats``: what the command can write, in order of preference for a suffix two formats
    share (a ``ros`` format listed after ``json`` with the suffix .json is chosen by --format
    only); ``fmt``: the ``--format`` given (None: from the suffix; ``default`` without one);
    ``inputs``: option label -> path or paths the command reads (None entries are skipped; use
    :func:`store_files` for a store); ``stdout``: whether ``-`` may mean standard output (for
    text formats).
    """
    names = [f.name for f in formats]
    by_name = {f.name: f for f in formats}
    if fmt is not None and fmt not in by_name:
        raise KnitcapError(f"unknown --format {fmt!r}; choose one of {', '.join(names)}")
    if os.fsdecode(path) == STDOUT:
        if not stdout:
            raise KnitcapError(f"{option} -: this command writes files only; give a file name")
        chosen = by_name.get(fmt or default or "")
        if chosen is None:
            raise KnitcapError(f"{option} - (standard output) needs --format ({', '.join(names)})")
        if chosen.binary:
            raise KnitcapError(
                f"{option} -: {chosen.name} is a binary format and is not written to standard output; "
                f"give a file name ending in {chosen.suffixes[0]}"
            )
        return OutputTarget(option, None, chosen.name, False)

    p = Path(path)
    shown = _show(p)
    for label, inp in _input_paths(inputs):
        if _same_file(p, inp):
            what = "" if _show(inp) == shown else f" {_show(inp)}"
            raise KnitcapError(
                f"{option} {shown} is the same file as the input {label}{what}: writing it would destroy "
                "the input; choose another output name"
            )
    suffix, named = _suffix_of(p, formats)
    if fmt is not None:
        chosen = by_name[fmt]
        own = any(p.name.lower().endswith(s.lower()) for s in chosen.suffixes)
        other = None if own else (named.name if named is not None else KNOWN_SUFFIXES.get(suffix))
        if other is not None and other != chosen.name:
            fix = f"name the file *{chosen.suffixes[0]}" + (
                f" or give --format {other}" if other in by_name else ""
            )
            raise KnitcapError(
                f"--format {fmt} does not match {option} {shown} (a {suffix} file is {other}); {fix}"
            )
    elif named is not None:
        chosen = named
    elif default is not None and suffix == "":
        chosen = by_name[default]
    else:
        wanted = ", ".join(f.suffixes[0] for f in formats)
        what = f"from the suffix {suffix!r}" if suffix else "without a suffix"
        raise KnitcapError(
            f"{option} {shown}: cannot tell the format {what}; name the file with one of {wanted}"
            + (" or give --format" if len(formats) > 1 else "")
        )

    check_writable_file(p, option)
    return OutputTarget(option, p, chosen.name, chosen.binary)


def check_distinct(*targets: OutputTarget | None) -> None:
    """Refuse two outputs of one command that are the same file (``--out x --plot x``)."""
    seen: list[OutputTarget] = []
    for t in targets:
        if t is None:
            continue
        for s in seen:
            same = (t.path is None and s.path is None) or (
                t.path is not None and s.path is not None and _same_file(t.path, s.path)
            )
            if same:
                raise KnitcapError(
                    f"{s.option} and {t.option} are both {t.display}; give them different names"
                )
        seen.append(t)
