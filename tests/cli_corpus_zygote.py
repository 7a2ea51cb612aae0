"""A fork server for the CLI corpus (tests/test_cli_corpus.py): it imports knitcap's command line
and the libraries its commands import lazily once, then forks one child per case. Each child is a
real process running ``knitcap.cli.main`` on the installed typer, with its own working folder,
environment, stdin (/dev/null), stdout and stderr (files), exactly as the ``knitcap`` script would
(``sys.exit(main())``: its exit code; the streams flushed). Forking saves the ~0.3-1 s of imports
each case would otherwise pay.

Protocol: one JSON object a line on stdin ``{"id", "argv", "cwd", "env", "stdout", "stderr",
"timeout", "cpu_limit", "started"}``; one JSON line on stdout per finished case ``{"id", "rc",
"wall", "cpu", "timed_out", "started", "busy"}``. A case is killed with its whole process group
when it runs past its ``timeout`` (wall), uses more than ``cpu_limit`` seconds of CPU ("busy": a
bad input is refused before any work, in well under a second), or shows the ``started`` regular
expression on stderr/stdout (it got past its checks into real work). At most ``--jobs`` children
run at once.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import select
import signal
import sys
import time

# single-threaded BLAS: no thread pool exists at fork time
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
os.environ.setdefault("MPLBACKEND", "Agg")
os.environ.setdefault("MUJOCO_GL", "egl")

PRELOAD = (
    "numpy",
    "scipy.spatial",
    "scipy.interpolate",
    "scipy.optimize",
    "cma",
    "rich.console",
    "rich.table",
    "rich.progress",
    "matplotlib.pyplot",
    "trimesh",
    "knitcap.store",
    "knitcap.fileio",
    "knitcap.head.model",
    "knitcap.head.cloud_io",
    "knitcap.head.pipeline",
    "knitcap.head.scene",
    "knitcap.head.camera",
    "knitcap.head.mannequin",
    "knitcap.policy.trajectory",
    "knitcap.policy.export",
    "knitcap.learn.session",
    "knitcap.learn.export",
    "knitcap.learn.plots",
    "knitcap.worlds",
    "knitcap.worlds.toy",
    "knitcap.studies.hyperparams",
    "knitcap.studies.head_fit",
)


def _preload() -> None:
    import importlib

    for name in PRELOAD:
        try:
            importlib.import_module(name)
        except Exception:  # an optional part: the child imports it (or fails) as a real run would
            pass
    import contextlib
    import io

    from knitcap.cli import main

    # one warm-up run of the error path (typer's and rich's lazy set-up: ~0.07 s a case otherwise)
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        for argv in (["--help"], ["sessions", "list", "--db", os.devnull + "-none"]):
            main(argv)


CAPS_BYPASSING_PERMISSIONS = (1, 2, 3, 9)  # DAC_OVERRIDE, DAC_READ_SEARCH, FOWNER, LINUX_IMMUTABLE


def drop_permission_bypass() -> bool:
    """Make file permissions bind for this process and its children, as they bind for any user
    but root: drop the capabilities that bypass them (capset, and the bounding set for programs
    it runs). True when they no longer hold (or never did)."""
    if os.geteuid() != 0:
        return True
    import ctypes

    class Header(ctypes.Structure):
        _fields_ = (("version", ctypes.c_uint32), ("pid", ctypes.c_int))

    class Data(ctypes.Structure):
        _fields_ = (
            ("effective", ctypes.c_uint32),
            ("permitted", ctypes.c_uint32),
            ("inheritable", ctypes.c_uint32),
        )

    libc = ctypes.CDLL(None, use_errno=True)
    for cap in CAPS_BYPASSING_PERMISSIONS:
        libc.prctl(24, cap, 0, 0, 0)  # PR_CAPBSET_DROP
    header, data = Header(0x20080522, 0), (Data * 2)()  # _LINUX_CAPABILITY_VERSION_3
    if libc.capget(ctypes.byref(header), data) != 0:
        return False
    mask = ~sum(1 << c for c in CAPS_BYPASSING_PERMISSIONS) & 0xFFFFFFFF
    data[0].effective &= mask
    data[0].permitted &= mask
    data[0].inheritable &= mask
    if libc.capset(ctypes.byref(header), data) != 0:
        return False
    check = (Data * 2)()
    libc.capget(ctypes.byref(header), check)
    return not check[0].effective & ~mask & 0xFFFFFFFF


def _child(case: dict) -> None:
    """In the forked child: become the case's process, then exit as ``sys.exit(main())`` does."""
    os.setsid()
    if case.get("unprivileged") and not drop_permission_bypass():
        os._exit(97)  # reported by the harness: permissions cannot be made to bind here
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGPIPE, signal.SIG_IGN)  # as CPython sets it at start-up
    os.chdir(case["cwd"])
    for key, value in case.get("env", {}).items():
        if value is None:
            os.environ.pop(key, None)
        else:
            os.environ[key] = value
    fd_in = os.open(os.devnull, os.O_RDONLY)
    fd_out = os.open(case["stdout"], os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    fd_err = os.open(case["stderr"], os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    for src, dst in ((fd_in, 0), (fd_out, 1), (fd_err, 2)):
        os.dup2(src, dst)
        os.close(src)
    sys.argv = ["knitcap", *case["argv"]]
    from knitcap.cli import main

    code = main()
    # what the interpreter's exit does that matters here (the streams are files): flush them;
    # finalising the hundreds of modules imported above would cost ~0.5 s of CPU a case
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    except Exception:
        code = 120
    os._exit(code)


TICK = os.sysconf("SC_CLK_TCK")


def session_cpu() -> dict[int, float]:
    """CPU seconds used so far by each session's processes (a case is a session: setsid), from /proc,
    so that the worker processes a command starts count too."""
    out: dict[int, float] = {}
    for name in os.listdir("/proc"):
        if not name.isdigit():
            continue
        try:
            with open(f"/proc/{name}/stat", "rb") as fh:
                fields = fh.read().decode("ascii", "replace").rsplit(")", 1)[1].split()
            sid = int(fields[3])
            out[sid] = out.get(sid, 0.0) + sum(int(x) for x in fields[11:15]) / TICK
        except (OSError, IndexError, ValueError):
            continue
    return out


def _matches(path: str, pattern: re.Pattern[str]) -> bool:
    try:
        with open(path, "rb") as fh:
            return bool(pattern.search(fh.read().decode("utf-8", "replace")))
    except OSError:
        return False


def serve(jobs: int) -> None:
    _preload()
    pending: list[dict] = []
    running: dict[int, tuple[dict, float, bool]] = {}
    eof = False
    buf = b""
    last_scan = 0.0
    while not eof or pending or running:
        # read new cases without blocking while children run
        if not eof:
            ready, _, _ = select.select([sys.stdin.buffer], [], [], 0.01 if (pending or running) else None)
            if ready:
                chunk = os.read(sys.stdin.fileno(), 1 << 16)
                if not chunk:
                    eof = True
                buf += chunk
                while b"\n" in buf:
                    line, buf = buf.split(b"\n", 1)
                    if line.strip():
                        pending.append(json.loads(line))
        while pending and len(running) < jobs:
            case = pending.pop(0)
            sys.stdout.flush()
            sys.stderr.flush()
            pid = os.fork()
            if pid == 0:
                _child(case)  # never returns
            running[pid] = (case, time.monotonic(), False)
        # reap finished children, kill late or started ones
        while running:
            try:
                pid, status, usage = os.wait4(-1, os.WNOHANG)
            except ChildProcessError:
                break
            if pid == 0:
                break
            case, t0, _ = running.pop(pid)
            timed_out = case.get("_killed") == "timeout"
            rc = os.waitstatus_to_exitcode(status)
            msg = {
                "id": case["id"],
                "rc": rc,
                "wall": time.monotonic() - t0,
                "cpu": usage.ru_utime + usage.ru_stime,
                "timed_out": timed_out,
                "started": case.get("_killed") == "started",
                "busy": case.get("_killed") == "busy",
            }
            sys.stdout.write(json.dumps(msg) + "\n")
            sys.stdout.flush()
        now = time.monotonic()
        cpu = session_cpu() if running and now - last_scan > 0.2 else {}
        if cpu:
            last_scan = now
        for pid, (case, t0, _) in list(running.items()):
            if "_killed" in case:
                continue
            why = None
            if now - t0 > case["timeout"]:
                why = "timeout"
            elif case.get("cpu_limit") and cpu.get(pid, 0.0) > case["cpu_limit"]:
                why = "busy"
            elif case.get("started") and int(now * 10) % 2 == 0:
                pat = re.compile(case["started"])
                if _matches(case["stderr"], pat) or _matches(case["stdout"], pat):
                    why = "started"
            if why is not None:
                case["_killed"] = why
                try:
                    os.killpg(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--jobs", type=int, default=2)
    serve(parser.parse_args().jobs)
