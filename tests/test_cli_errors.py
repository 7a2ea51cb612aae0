"""The command line's one error path (knitcap.cli.main), tried in real processes against the
installed typer: usage, internal errors (--debug, KNITCAP_DEBUG), Ctrl-C, a closed pipe,
missing optional extras, undecodable arguments."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from knitcap.learn.session import LearningSession, SessionConfig
from knitcap.store import Store
from knitcap.worlds.toy import ToyWorld

KNITCAP = [sys.executable, "-m", "knitcap"]


def _run(*args: str, env: dict[str, str] | None = None, **kw: object) -> subprocess.CompletedProcess[str]:
    e = {k: v for k, v in os.environ.items() if k != "KNITCAP_DEBUG"}
    e.update(env or {})
    return subprocess.run([*KNITCAP, *args], capture_output=True, text=True, timeout=120, env=e, **kw)  # type: ignore[call-overload]


def _patched(code: str, *args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    """``knitcap ARGS`` in a process where ``code`` ran first (to plant a fault)."""
    script = f"import sys\n{code}\nfrom knitcap.cli import main\nsys.exit(main())\n"
    e = {k: v for k, v in os.environ.items() if k != "KNITCAP_DEBUG"}
    e.update(env or {})
    return subprocess.run(
        [sys.executable, "-c", script, *args], capture_output=True, text=True, timeout=120, env=e
    )


def _stopping_sessions(body: str, *imports: str) -> str:
    """Code that plants ``body`` (indented into ``def stop(self):``) as ``Store.sessions``, the call
    that ``sessions list`` makes first."""
    lines = ["import knitcap.store.core as c", *imports, "def stop(self):"]
    lines += ["    " + ln for ln in body.splitlines()]
    return "\n".join([*lines, "c.Store.sessions = stop", ""])


def _one_error_line(proc: subprocess.CompletedProcess[str]) -> str:
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("knitcap: ")]
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr + proc.stdout
    return lines[0]


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    db = tmp_path_factory.mktemp("errors") / "s.sqlite"
    world = ToyWorld()
    with Store(db) as st:
        for seed in range(1, 41):  # enough rows that a listing fills a pipe
            LearningSession.create(
                world, SessionConfig(seed=seed, max_rollouts=1, stop_rule="budget"), st, world_name="toy"
            )
    return db


def test_no_arguments_prints_the_usage_on_stderr_and_exits_2() -> None:
    proc = _run()
    assert proc.returncode == 2 and proc.stdout == ""
    assert "Usage: knitcap" in proc.stderr and "sessions" in proc.stderr
    assert _one_error_line(proc).startswith("knitcap: error: no command given")
    group = _run("sessions")
    assert group.returncode == 2 and "Usage: knitcap sessions" in group.stderr
    assert "export" in group.stderr and _one_error_line(group).startswith(
        "knitcap: error: sessions: no command"
    )
    helped = _run("--help")
    assert helped.returncode == 0 and "Usage: knitcap" in helped.stdout and "--debug" in helped.stdout


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (("--bogus",), "No such option: --bogus (see 'knitcap --help')"),
        (("learn", "-N", "abc", "--db", "x.sqlite"), "learn: Invalid value for"),
        (("sessions", "export"), "sessions export: Missing argument 'ID|latest'"),
        (("trajectory", "--head", "h.json"), "trajectory: Missing option"),
        (("frobnicate",), "No such command 'frobnicate'"),
    ],
)
def test_usage_errors_are_one_line_exit_2(tmp_path: Path, args: tuple[str, ...], needle: str) -> None:
    proc = _run(*args, cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    line = _one_error_line(proc)
    assert line.startswith("knitcap: error: ") and needle in line, line
    assert list(tmp_path.iterdir()) == []


BUG = "import knitcap.store.core as c\nc.Store.sessions = lambda self: {}['no such key']"


def test_an_internal_error_is_one_line_and_its_traceback_comes_with_debug(store: Path) -> None:
    proc = _patched(BUG, "sessions", "list", "--db", str(store))
    assert proc.returncode == 1
    line = _one_error_line(proc)
    assert line.startswith("knitcap: error: internal error: KeyError: 'no such key'") and "--debug" in line
    for debug in (
        _patched(BUG, "--debug", "sessions", "list", "--db", str(store)),
        _patched(BUG, "sessions", "list", "--db", str(store), "--debug"),
        _patched(BUG, "sessions", "list", "--db", str(store), env={"KNITCAP_DEBUG": "1"}),
    ):
        assert debug.returncode == 1
        assert "Traceback (most recent call last)" in debug.stderr and "KeyError" in debug.stderr
        assert debug.stderr.strip().splitlines()[-1] == line


def test_a_knitcap_error_with_debug_keeps_its_exit_code(tmp_path: Path) -> None:
    proc = _run("sessions", "list", "--db", str(tmp_path / "none.sqlite"), "--debug")
    assert proc.returncode == 2 and "no session store" in proc.stderr.strip().splitlines()[-1]


def test_ctrl_c_is_one_line_and_exit_130(store: Path) -> None:
    planted = _patched(
        _stopping_sessions("raise KeyboardInterrupt"),
        "sessions",
        "list",
        "--db",
        str(store),
    )
    assert planted.returncode == 130 and _one_error_line(planted) == "knitcap: interrupted"
    told = _patched(
        _stopping_sessions(
            "raise Interrupted('every finished rollout is stored; resume with --resume 1')",
            "from knitcap.errors import Interrupted",
        ),
        "sessions",
        "list",
        "--db",
        str(store),
    )
    assert told.returncode == 130
    assert (
        _one_error_line(told)
        == "knitcap: interrupted: every finished rollout is stored; resume with --resume 1"
    )
    # a real SIGINT, in the middle of real work
    proc = subprocess.Popen(
        [
            *KNITCAP,
            "study",
            "hyperparams",
            "--panel",
            "a",
            "--sessions",
            "400",
            "--engine",
            "pycma",  # one session at a time: minutes of work, never done when the signal comes
            "--workers",
            "1",
            "--out",
            str(store.parent / "hp"),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    time.sleep(4)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and err.strip().splitlines()[-1] == "knitcap: interrupted"


def test_ctrl_c_inside_exec_of_a_string_is_still_exit_130_under_python_m(store: Path, tmp_path: Path) -> None:
    """A Ctrl-C that lands in code run by exec() of a string (SciPy does exec("from numpy import *")
    while it is imported) made CPython end ``python -m knitcap`` by SIGINT (returncode -2) after
    the CLI had printed its line and returned 130: found by the real-SIGINT test above on a loaded
    machine, reproduced 4 times in 6 at 0.6 s. Planted here, run as ``python -m`` (the console
    script and ``python -c`` exit through SystemExit and never showed it)."""
    site = tmp_path / "site"
    site.mkdir()
    (site / "sitecustomize.py").write_text(_stopping_sessions("exec('raise KeyboardInterrupt')"))
    env = {k: v for k, v in os.environ.items() if k != "KNITCAP_DEBUG"}
    env["PYTHONPATH"] = os.pathsep.join([str(site), *filter(None, [env.get("PYTHONPATH")])])
    proc = subprocess.run(
        [*KNITCAP, "sessions", "list", "--db", str(store)],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
    )
    assert proc.returncode == 130, proc.stderr
    assert _one_error_line(proc) == "knitcap: interrupted"


def test_an_import_interrupted_by_ctrl_c_is_an_interrupt_not_an_internal_error(store: Path) -> None:
    """A compiled extension whose initialisation is interrupted raises ImportError("initialization
    failed") from the KeyboardInterrupt (pybind11 does): seen as exit 1, "internal error", on a
    Ctrl-C 0.9 s after the start; it is an interrupt."""
    planted = _patched(
        _stopping_sessions(
            "try:\n    raise KeyboardInterrupt\n"
            "except KeyboardInterrupt as exc:\n    raise ImportError('initialization failed') from exc"
        ),
        "sessions",
        "list",
        "--db",
        str(store),
    )
    assert planted.returncode == 130 and _one_error_line(planted) == "knitcap: interrupted"


@pytest.mark.parametrize(
    "args",
    [
        ("sessions", "list", "--db", "{db}"),
        ("sessions", "list", "--db", "{db}", "--json"),
        ("sessions", "export", "1", "--db", "{db}", "--out", "-"),
        ("--help",),
        ("learn", "--help"),
    ],
)
def test_a_closed_stdout_is_no_traceback(store: Path, args: tuple[str, ...]) -> None:
    """``knitcap ... | head -1``: the reader is gone before (or while) the command writes."""
    argv = [a.replace("{db}", str(store)) for a in args]
    r, w = os.pipe()
    os.close(r)  # the reader has gone
    try:
        proc = subprocess.run([*KNITCAP, *argv], stdout=w, stderr=subprocess.PIPE, text=True, timeout=120)
    finally:
        os.close(w)
    assert proc.returncode == 141, proc.stderr
    assert proc.stderr == ""
    # and through a real pipe into head -1
    shell = subprocess.run(
        " ".join([*KNITCAP, *argv]) + " | head -c 10 > /dev/null; echo ${PIPESTATUS[0]}",
        shell=True,
        executable="/bin/bash",
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert shell.stdout.strip() in ("0", "141") and "Traceback" not in shell.stderr, shell.stderr


@pytest.mark.parametrize(
    ("module", "args", "extra"),
    [
        ("mujoco", ("rollout", "--world", "cloth", "--controls", "0.8,0.8,0.8,0.8"), "cloth"),
        ("fastapi", ("console", "--db", "{tmp}/c.sqlite"), "console"),
        ("uvicorn", ("console", "--db", "{tmp}/c.sqlite"), "console"),
        ("pyarrow", ("sessions", "export", "1", "--db", "{db}", "--out", "{tmp}/r.parquet"), "study"),
    ],
)
def test_a_missing_extra_names_the_pip_extra(
    tmp_path: Path, store: Path, module: str, args: tuple[str, ...], extra: str
) -> None:
    argv = [a.replace("{tmp}", str(tmp_path)).replace("{db}", str(store)) for a in args]
    proc = _patched(f"sys.modules[{module!r}] = None", *argv)
    assert proc.returncode == 2, proc.stderr
    line = _one_error_line(proc)
    assert f"pip install 'knitcap[{extra}]'" in line and module in line, line
    assert not (tmp_path / "r.parquet").exists()


def test_undecodable_arguments(tmp_path: Path) -> None:
    name = os.fsencode(tmp_path) + b"/\xff\xfe.sqlite"
    proc = subprocess.run([*KNITCAP, "sessions", "list", "--db", name], capture_output=True, timeout=60)
    assert proc.returncode == 2
    err = proc.stderr.decode("utf-8", "backslashreplace")
    assert err.count("knitcap: error:") == 1 and "Traceback" not in err and "no session store" in err
