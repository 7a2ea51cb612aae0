"""Running the CLI corpus (tables in tests/cli_corpus_tables.py): fixtures, one folder a case,
the fork server (tests/cli_corpus_zygote.py) or a real ``knitcap`` process, and the verdict.

A case passes when the command exits with code 2, stderr has exactly one ``knitcap: error:``
line and no traceback, every file of the case's folder is byte-identical afterwards (special
files by type) and no file appeared, and it finished before its timeout without getting into
real work (its ``started`` pattern). ``python scripts/cli_corpus_table.py`` prints the table per
command; tests/test_cli_corpus.py asserts each case.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import re
import shutil
import socket
import sqlite3
import stat
import subprocess
import sys
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
ZYGOTE = Path(__file__).with_name("cli_corpus_zygote.py")
TRACEBACK = "Traceback (most recent call last)"
ERROR_PREFIX = "knitcap: error:"
PARSER_ERRORS = re.compile(r"No such option|Missing (option|argument|parameter)|unexpected extra argument")


@dataclass(frozen=True)
class Case:
    """One bad input. ``argv`` runs in the case's folder (relative names are the copies of
    ``files``); ``setup`` prepares the folder (see :func:`prepare`); ``kind`` "value" means the
    command's own check must answer (not the parser: a renamed flag cannot pass for a checked
    value); ``needle`` must be in the error line (case-insensitive); ``mode`` "fork" (the fork
    server), "exec" (a real ``python -m knitcap``) or "unprivileged" (exec without root's file
    permission bypass); ``owner`` marks a known failure of a file this corpus' author does not
    own (``pytest.mark.xfail(strict=True)``)."""

    command: str
    label: str
    argv: tuple[str, ...]
    files: tuple[str, ...] = ()
    setup: tuple[str, ...] = ()
    kind: str = "value"
    needle: str | None = None
    mode: str = "fork"
    env: tuple[tuple[str, str | None], ...] = ()
    started: str | None = None
    timeout: float = 20.0
    cpu_limit: float = 1.5
    owner: str | None = None

    @property
    def id(self) -> str:
        return f"{self.command}: {self.label}"


def _norm(text: str) -> str:
    """For the needle check: case and the spelling of option words (lambda-pre, lambda_pre) aside."""
    return text.lower().replace("_", "-")


@dataclass
class Result:
    """What a case did."""

    case: Case
    rc: int | None
    stdout: str
    stderr: str
    wall: float
    cpu: float
    timed_out: bool = False
    started: bool = False
    busy: bool = False
    modified: list[str] = field(default_factory=list)
    created: list[str] = field(default_factory=list)

    @property
    def error_lines(self) -> list[str]:
        return [ln for ln in self.stderr.splitlines() if ln.startswith(ERROR_PREFIX)]

    @property
    def traceback(self) -> bool:
        return TRACEBACK in self.stderr or TRACEBACK in self.stdout

    @property
    def internal(self) -> bool:
        return any("internal error" in ln for ln in self.error_lines)

    def problems(self) -> list[str]:
        """Why the case failed (empty: it passed)."""
        out = []
        if self.timed_out:
            out.append(f"hung (killed after {self.case.timeout:.0f} s)")
        if self.started:
            out.append("accepted: it got past its checks into real work (killed)")
        if self.busy:
            out.append(
                f"still working after {self.case.cpu_limit:g} s of CPU: not refused before the work (killed)"
            )
        if self.traceback:
            out.append("traceback")
        killed = self.timed_out or self.started or self.busy
        if not killed and self.rc != 2:
            out.append(f"exit code {self.rc}, not 2")
        lines = self.error_lines
        if not killed and len(lines) != 1:
            out.append(f"{len(lines)} '{ERROR_PREFIX}' lines, not 1")
        if self.internal:
            out.append("an internal error, not a checked one")
        if lines and self.case.kind == "value" and PARSER_ERRORS.search(lines[0]):
            out.append("a parser error where the command's own check was expected (a renamed flag?)")
        if lines and self.case.needle and _norm(self.case.needle) not in _norm(lines[0]):
            out.append(f"the error does not mention {self.case.needle!r}")
        if self.modified:
            out.append(f"inputs modified: {', '.join(self.modified)}")
        if self.created:
            out.append(f"files created: {', '.join(self.created)}")
        return out

    def summary(self) -> str:
        err = self.stderr.strip().splitlines()
        tail = " | ".join(err[-3:])[-600:]
        verdict = "; ".join(self.problems()) or "ok"
        return f"{self.case.id}: {verdict} -- argv {list(self.case.argv)} -- stderr: {tail}"


# -- fixtures ------------------------------------------------------------------------------------
def _knitcap(*args: str, cwd: Path) -> None:
    subprocess.run(
        [sys.executable, "-m", "knitcap", *args], cwd=cwd, check=True, capture_output=True, timeout=300
    )


def build_fixtures(base: Path) -> Path:
    """The valid inputs the cases start from (each case works on copies of them)."""
    import numpy as np

    from knitcap.head.model import save_head
    from knitcap.head.standard import standard_head
    from knitcap.learn.session import LearningSession, SessionConfig
    from knitcap.store import Store
    from knitcap.worlds.toy import ToyWorld

    fx = base / "fixtures"
    fx.mkdir(parents=True, exist_ok=True)
    head = standard_head()
    save_head(head, fx / "head.json")
    mm = head.to_dict()
    mm["center"] = [1000 * c for c in mm["center"]]
    mm["semi_axes"] = [75.0, 100.0, 100.0]
    mm["units"] = "mm"
    (fx / "head_mm.json").write_text(json.dumps(mm, indent=2))
    huge = head.to_dict()
    huge["semi_axes"] = [75.0, 100.0, 100.0]  # metres: a 200 m head
    (fx / "head_huge.json").write_text(json.dumps(huge, indent=2))
    (fx / "head_nan.json").write_text(json.dumps(head.to_dict()).replace("0.08", "NaN"))
    (fx / "garbage.bin").write_bytes(bytes(np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8)))
    (fx / "empty.txt").write_bytes(b"")
    (fx / "text.json").write_text('{"schema": "something/else"}\n')

    _knitcap("render-depth", "--mannequin", "--out", str(fx / "cloud.ply"), cwd=fx)
    (fx / "cloud.ply.truth.json").unlink(missing_ok=True)
    from knitcap.head.mannequin import mannequin_mesh

    mannequin_mesh(1.0, subdivisions=4).export(fx / "mesh.ply")

    db = fx / "store.sqlite"
    world = ToyWorld()
    with Store(db) as store:
        LearningSession.create(
            world, SessionConfig(seed=3, max_rollouts=24, stop_rule="budget"), store, world_name="toy"
        ).run()
        s = LearningSession.create(world, SessionConfig(seed=4, max_rollouts=60), store, world_name="toy")
        cands = s.next_candidates()
        for c in cands[:2]:
            s.report(c.rollout_id, world.rollout(c.policy, seed=c.seed))
    Store(fx / "empty_store.sqlite").close()
    return fx


def leave_wal(db: Path) -> None:
    """Commit one more transaction to ``db`` that stays in its -wal (a killed writer's files)."""
    code = (
        "import os, sqlite3, sys\n"
        "con = sqlite3.connect(sys.argv[1], isolation_level=None)\n"
        "con.execute('PRAGMA wal_autocheckpoint=0')\n"
        "con.execute(\"UPDATE sessions SET stop_reason = 'wal-only' WHERE id = 1\")\n"
        "os._exit(0)\n"
    )
    subprocess.run([sys.executable, "-c", code, str(db)], check=True, timeout=60)


# -- case folders --------------------------------------------------------------------------------
def _digest(path: Path) -> str:
    st = path.lstat()
    if stat.S_ISLNK(st.st_mode):
        return "link:" + os.readlink(path)
    if stat.S_ISDIR(st.st_mode):
        return f"dir:{stat.S_IMODE(st.st_mode):o}"
    if not stat.S_ISREG(st.st_mode):
        return f"special:{stat.S_IFMT(st.st_mode)}"
    with path.open("rb") as fh:
        return hashlib.sha256(fh.read()).hexdigest()


def snapshot(folder: Path) -> dict[str, str]:
    """Every entry under ``folder`` -> its content hash (or type)."""
    out = {}
    for root, dirs, files in os.walk(folder):
        for name in dirs + files:
            p = Path(root) / name
            with contextlib.suppress(OSError):
                out[str(p.relative_to(folder))] = _digest(p)
    return out


def _sql(db: Path, statement: str) -> None:
    con = sqlite3.connect(db)
    con.execute(statement)
    con.commit()
    con.close()


def prepare(case: Case, folder: Path, fixtures: Path, held: list[Any]) -> dict[str, str]:
    """Make the case's folder: copies of its files, then its setup steps; returns placeholders."""
    folder.mkdir(parents=True)
    for name in case.files:
        shutil.copyfile(fixtures / name, folder / name)
    subs = {}
    for step in case.setup:
        kind, _, arg = step.partition(":")
        if kind == "sql":  # sql:FILE:STATEMENT
            name, _, statement = arg.partition(":")
            _sql(folder / name, statement)
        elif kind == "walify":  # walify:FILE: one more commit left only in FILE's -wal
            leave_wal(folder / arg)
        elif kind == "truncate":  # truncate:FILE: its first half
            data = (folder / arg).read_bytes()
            (folder / arg).write_bytes(data[: len(data) // 2])
        elif kind == "emptystore":  # store.sqlite without sessions
            shutil.copyfile(fixtures / "empty_store.sqlite", folder / "store.sqlite")
        elif kind == "mkdir":
            (folder / arg).mkdir(parents=True)
        elif kind == "rodir":  # a folder nobody may write (the case runs unprivileged)
            (folder / arg).mkdir(parents=True, exist_ok=True)
        elif kind == "rofile":
            pass  # chmod after the snapshot's first pass, see lock()
        elif kind == "fifo":
            os.mkfifo(folder / arg)
        elif kind == "symlink":  # symlink:NAME=TARGET
            name, _, target = arg.partition("=")
            os.symlink(target, folder / name)
        elif kind == "hardlink":
            name, _, target = arg.partition("=")
            os.link(folder / target, folder / name)
        elif kind == "write":  # write:NAME=TEXT
            name, _, text = arg.partition("=")
            (folder / name).write_text(text)
        elif kind == "busyport":
            sock = socket.socket()
            sock.bind(("127.0.0.1", 0))
            sock.listen(1)
            held.append(sock)
            subs["port"] = str(sock.getsockname()[1])
        elif kind == "freeport":
            with socket.socket() as sock:
                sock.bind(("127.0.0.1", 0))
                subs["port"] = str(sock.getsockname()[1])
        else:
            raise ValueError(f"unknown setup step {step!r}")
    return subs


def lock(case: Case, folder: Path) -> None:
    """Apply the permission steps (after the folder is complete)."""
    for step in case.setup:
        kind, _, arg = step.partition(":")
        if kind == "rodir":
            os.chmod(folder / arg, 0o555)
        elif kind == "rofile":
            os.chmod(folder / arg, 0o444)
        elif kind == "rofolder":  # the case's own folder read-only
            os.chmod(folder, 0o555)


def unlock(folder: Path) -> None:
    for root, dirs, _ in os.walk(folder):
        for d in dirs:
            with contextlib.suppress(OSError):
                os.chmod(Path(root) / d, 0o755)
    with contextlib.suppress(OSError):
        os.chmod(folder, 0o755)


# -- running -------------------------------------------------------------------------------------
class Zygote:
    """The fork server process; its results are collected by a thread (no pipe can fill up)."""

    def __init__(self, jobs: int) -> None:
        import threading

        env = dict(os.environ)
        env.pop("KNITCAP_DEBUG", None)
        self.proc = subprocess.Popen(
            [sys.executable, str(ZYGOTE), "--jobs", str(jobs)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            env=env,
            cwd=REPO,
        )
        self.results: dict[str, dict[str, Any]] = {}
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            msg = json.loads(line)
            self.results[msg["id"]] = msg

    def submit(self, msg: dict[str, Any]) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write((json.dumps(msg) + "\n").encode())
        self.proc.stdin.flush()

    def finish(self, timeout: float) -> None:
        """No more cases: wait for the running ones (at most ``timeout`` s)."""
        assert self.proc.stdin is not None
        self.proc.stdin.close()
        try:
            self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        self._reader.join(timeout=10)

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.proc.kill()
        self.proc.wait(timeout=30)


def _session_cpu(sid: int) -> float:
    """CPU seconds of the processes of session ``sid`` (a case and the workers it started)."""
    total = 0.0
    for name in os.listdir("/proc"):
        if not name.isdigit():
            continue
        try:
            with open(f"/proc/{name}/stat", "rb") as fh:
                fields = fh.read().decode("ascii", "replace").rsplit(")", 1)[1].split()
            if int(fields[3]) == sid:
                total += sum(int(x) for x in fields[11:15]) / os.sysconf("SC_CLK_TCK")
        except (OSError, IndexError, ValueError):
            continue
    return total


def _exec(case: Case, argv: list[str], cwd: Path, out: Path, err: Path) -> dict[str, Any]:
    """A case as a real process (``python -m knitcap``), watched as the fork server watches."""
    env = dict(os.environ)
    env.pop("KNITCAP_DEBUG", None)
    for k, v in case.env:
        if v is None:
            env.pop(k, None)
        else:
            env[k] = v
    t0 = time.monotonic()
    with out.open("wb") as fo, err.open("wb") as fe:
        proc = subprocess.Popen(
            [sys.executable, "-m", "knitcap", *argv],
            cwd=cwd,
            stdin=subprocess.DEVNULL,
            stdout=fo,
            stderr=fe,
            env=env,
            start_new_session=True,
        )
    killed = None
    # the interpreter start-up and imports of a real process: allowed on top of the case's CPU limit
    limit = case.cpu_limit + 3.0
    while True:
        pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
        if pid:
            break
        if killed is None:
            if time.monotonic() - t0 > case.timeout:
                killed = "timeout"
            elif _session_cpu(proc.pid) > limit:
                killed = "busy"
            if killed is not None:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(proc.pid, 9)
        time.sleep(0.1)
    proc.returncode = os.waitstatus_to_exitcode(status)
    return {
        "rc": proc.returncode,
        "wall": time.monotonic() - t0,
        "cpu": usage.ru_utime + usage.ru_stime,
        "timed_out": killed == "timeout",
        "busy": killed == "busy",
    }


def run_cases(
    cases: Iterable[Case], workdir: Path, *, jobs: int = 3, fixtures: Path | None = None
) -> dict[str, Result]:
    """Run ``cases`` (ids unique) and return their results by id."""
    cases = list(cases)
    fx = fixtures if fixtures is not None else build_fixtures(workdir)
    held: list[Any] = []
    pending: dict[str, tuple[Case, Path, Path, Path, dict[str, str]]] = {}
    results: dict[str, Result] = {}
    zygote = Zygote(jobs)
    execs = []
    try:
        for i, case in enumerate(cases):
            folder = workdir / "cases" / f"{i:04d}"
            io_dir = workdir / "io"
            io_dir.mkdir(parents=True, exist_ok=True)
            subs = prepare(case, folder, fx, held)
            argv = [a.format(**subs) if "{" in a else a for a in case.argv]
            before = snapshot(folder)
            lock(case, folder)
            out, err = io_dir / f"{i:04d}.out", io_dir / f"{i:04d}.err"
            pending[case.id] = (case, folder, out, err, before)
            if case.mode in ("fork", "unprivileged"):
                env = dict(case.env)
                zygote.submit(
                    {
                        "id": case.id,
                        "argv": argv,
                        "cwd": str(folder),
                        "env": env,
                        "stdout": str(out),
                        "stderr": str(err),
                        "timeout": case.timeout,
                        "cpu_limit": case.cpu_limit,
                        "started": case.started,
                        "unprivileged": case.mode == "unprivileged",
                    }
                )
            else:
                execs.append((case, argv, folder, out, err))
        raw: dict[str, dict[str, Any]] = {}
        from concurrent.futures import ThreadPoolExecutor

        def run_exec(item: tuple[Case, list[str], Path, Path, Path]) -> None:
            case, argv, folder, out, err = item
            raw[case.id] = _exec(case, argv, folder, out, err)

        with ThreadPoolExecutor(max_workers=2) as pool:
            list(pool.map(run_exec, execs))
        zygote.finish(timeout=900)
        raw.update(zygote.results)
    finally:
        zygote.close()
        for s in held:
            s.close()
    for cid, (case, folder, out, err, before) in pending.items():
        msg = raw.get(cid, {"rc": None, "wall": 0.0, "cpu": 0.0, "timed_out": True})
        unlock(folder)
        after = snapshot(folder)
        res = Result(
            case=case,
            rc=msg.get("rc"),
            stdout=out.read_text(errors="replace") if out.exists() else "",
            stderr=err.read_text(errors="replace") if err.exists() else "",
            wall=float(msg.get("wall", 0.0)),
            cpu=float(msg.get("cpu", 0.0)),
            timed_out=bool(msg.get("timed_out")),
            started=bool(msg.get("started")),
            busy=bool(msg.get("busy")),
            modified=sorted(k for k in before if k not in after or after[k] != before[k]),
            created=sorted(k for k in after if k not in before),
        )
        if msg.get("rc") == 97 and case.mode == "unprivileged":
            res.stderr = "file permissions cannot be made to bind here (capset refused): case not run"
        results[cid] = res
    return results


TABLE_COLUMNS = (
    "cases",
    "clean",
    "traceback",
    "internal",
    "wrong_exit",
    "modified",
    "created",
    "hung",
    "accepted",
)
"""The columns of the corpus table (issue 12's), in order."""


def table(results: dict[str, Result]) -> str:
    """The issue's table: per command, cases, clean errors, tracebacks, internal errors, wrong
    exits, inputs modified, files created, hung (wall timeout), accepted (got into real work:
    killed on its ``started`` output or its CPU limit)."""
    rows: dict[str, dict[str, int]] = {}
    for r in results.values():
        row = rows.setdefault(r.case.command, dict.fromkeys(TABLE_COLUMNS, 0))
        row["cases"] += 1
        row["clean"] += not r.problems()
        row["traceback"] += r.traceback
        row["internal"] += r.internal
        row["wrong_exit"] += not r.timed_out and not r.started and r.rc != 2
        row["modified"] += bool(r.modified)
        row["created"] += bool(r.created)
        row["hung"] += r.timed_out
        row["accepted"] += r.started
    cols = list(TABLE_COLUMNS)
    lines = ["| command | " + " | ".join(cols) + " |", "|---|" + "---:|" * len(cols)]
    total = dict.fromkeys(cols, 0)
    for cmd in sorted(rows):
        lines.append(f"| {cmd} | " + " | ".join(str(rows[cmd][c]) for c in cols) + " |")
        for c in cols:
            total[c] += rows[cmd][c]
    lines.append("| **all** | " + " | ".join(f"**{total[c]}**" for c in cols) + " |")
    return "\n".join(lines)
