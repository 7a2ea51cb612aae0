"""The ``knitcap`` command: thin; it parses, calls the library, prints and exits.

Each group of commands lives in its own module (one idea a file) and registers itself on the
application in :mod:`knitcap.cli.app`. The error path is one for every command (:func:`main`):

=========  ==============================================================================
exit code  when (stderr gets at most one ``knitcap: ...`` line; never a traceback)
=========  ==============================================================================
0          success, and ``--help``
1          an unexpected internal error (a bug): one line; the traceback too with ``--debug``
           or ``KNITCAP_DEBUG=1``
2          bad usage or a bad value: an unknown option, a missing argument, ``--N abc``, a
           :class:`~knitcap.errors.KnitcapError` (a malformed file, an impossible parameter, an
           output over an input...), an unreadable or unwritable path, a missing optional extra
           (``pip install 'knitcap[cloth]'``); ``knitcap`` (or a group) without a command: its
           usage on stderr
130        interrupted (Ctrl-C)
141        standard output closed early (``knitcap sessions list ... | head -1``): silent
=========  ==============================================================================
"""

from __future__ import annotations

import importlib
import os
import sys
import traceback
from typing import Any

from knitcap.errors import Interrupted, KnitcapError

COMMAND_MODULES = (
    "knitcap.cli.policy_cmd",
    "knitcap.cli.head_cmd",
    "knitcap.cli.head_study_cmd",
    "knitcap.cli.learn_cmd",
    "knitcap.cli.sessions_cmd",
    "knitcap.cli.world_cmd",
    "knitcap.cli.study_cmd",
    "knitcap.cli.study_learners_cmd",
    "knitcap.cli.study_cloth_cmd",
    "knitcap.cli.console_cmd",
    "knitcap.cli.demo_cmd",
)

EXIT_OK, EXIT_INTERNAL, EXIT_USAGE, EXIT_INTERRUPTED, EXIT_PIPE = 0, 1, 2, 130, 141

# optional dependencies -> the extra that installs them (pyproject.toml)
OPTIONAL_EXTRAS = {
    "mujoco": "cloth",
    "imageio": "cloth",
    "imageio_ffmpeg": "cloth",
    "dask": "study",
    "distributed": "study",
    "pyarrow": "study",
    "fastapi": "console",
    "starlette": "console",
    "uvicorn": "console",
    "roslibpy": "console",
    "websockets": "console",
    "httpx": "console",
}


def build_app():
    """The application with every command module registered."""
    from knitcap.cli.app import app

    for name in COMMAND_MODULES:
        importlib.import_module(name)
    return app


def _debug_requested(args: list[str]) -> tuple[bool, list[str]]:
    """Take ``--debug`` out of ``args`` (anywhere before a ``--``); KNITCAP_DEBUG=1 also asks."""
    debug = os.environ.get("KNITCAP_DEBUG", "").strip().lower() in ("1", "true", "yes", "on")
    out: list[str] = []
    for i, a in enumerate(args):
        if a == "--":
            out.extend(args[i:])
            break
        if a == "--debug":
            debug = True
        else:
            out.append(a)
    return debug, out


def _one_line(text: Any) -> str:
    return " ".join(str(text).split())


def _say(text: str) -> None:
    """One line on stderr; the error path itself never fails."""
    try:
        print(text, file=sys.stderr, flush=True)
    except Exception:  # stderr closed or unencodable: nothing more can be said
        pass


def _click_modules() -> list[Any]:
    """The click packages whose exceptions may reach us: typer >= 0.2x bundles its own
    (``typer._click``), older typer uses ``click``; both are looked up, whichever is installed."""
    mods = []
    for name in ("typer._click.exceptions", "click.exceptions"):
        try:
            mods.append(importlib.import_module(name))
        except ImportError:
            continue
    return mods


def _exception_types() -> dict[str, tuple[type[BaseException], ...]]:
    import typer

    kinds: dict[str, list[type[BaseException]]] = {"usage": [], "click": [], "exit": [], "abort": []}
    for m in _click_modules():
        for key, attr in (
            ("usage", "UsageError"),
            ("click", "ClickException"),
            ("exit", "Exit"),
            ("abort", "Abort"),
        ):
            cls = getattr(m, attr, None)
            if isinstance(cls, type) and cls not in kinds[key]:
                kinds[key].append(cls)
    for key, attr in (("exit", "Exit"), ("abort", "Abort")):
        cls = getattr(typer, attr, None)
        if isinstance(cls, type) and cls not in kinds[key]:
            kinds[key].append(cls)
    return {k: tuple(v) for k, v in kinds.items()}


def _stdout_broken() -> bool:
    """Whether standard output is a pipe whose reader has gone (POLLERR on its write end)."""
    try:
        import select

        p = select.poll()
        p.register(sys.stdout.fileno(), select.POLLOUT)
        return any(ev & (select.POLLERR | select.POLLHUP) for _, ev in p.poll(0))
    except (OSError, ValueError, AttributeError):
        return False


def _fd_identity(fd: int) -> tuple[int, int] | None:
    try:
        st = os.fstat(fd)
    except OSError:
        return None
    return (st.st_dev, st.st_ino)


def _stdout_given_up(start: tuple[int, int] | None) -> bool:
    """Whether standard output is broken, or was pointed at /dev/null because it broke (rich does
    that on a broken pipe, then exits with code 1)."""
    if _stdout_broken():
        return True
    now = _fd_identity(1)
    return start is not None and now != start and now == _devnull_identity()


def _devnull_identity() -> tuple[int, int] | None:
    try:
        st = os.stat(os.devnull)
    except OSError:
        return None
    return (st.st_dev, st.st_ino)


def _silence_stdout() -> None:
    """Point stdout at /dev/null so that the interpreter's final flush cannot complain."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):
        pass


def _command_path(exc: Any) -> str:
    ctx = getattr(exc, "ctx", None)
    return getattr(ctx, "command_path", None) or "knitcap"


def _where(path: str) -> str:
    """'knitcap learn' -> 'learn: ' (the root command needs no prefix)."""
    sub = path.split(" ", 1)[1] if " " in path else ""
    return f"{sub}: " if sub else ""


def _usage_line(exc: Any) -> str:
    """One line for a click/typer usage error: what was wrong and where the help is."""
    try:
        msg = exc.format_message()
    except Exception:
        msg = str(exc)
    msg = _one_line(msg) or "bad usage"
    path = _command_path(exc)
    return f"knitcap: error: {_where(path)}{msg} (see '{path} --help')"


def _no_command(exc: Any) -> None:
    """``knitcap`` or a group without a command: its usage on stderr, then one error line."""
    ctx = getattr(exc, "ctx", None)
    path = _command_path(exc)
    try:
        if ctx is not None:
            import contextlib

            with contextlib.redirect_stdout(sys.stderr):  # typer's rich help prints to sys.stdout
                text = ctx.get_help()
                if text:
                    print(text)
    except Exception:
        pass
    _say(
        f"knitcap: error: {_where(path)}no command given; choose one of the commands above "
        f"(see '{path} --help')"
    )


def _missing_extra(exc: ImportError) -> str | None:
    name = (getattr(exc, "name", None) or "").split(".")[0]
    extra = OPTIONAL_EXTRAS.get(name)
    if extra is None:
        return None
    return (
        f"knitcap: error: this command needs {name}, which is not installed (or failed to import: "
        f"{_one_line(exc)}); install it with: pip install 'knitcap[{extra}]'"
    )


def _run(args: list[str]) -> int:
    app = build_app()
    rv = app(args=args, standalone_mode=False, prog_name="knitcap")
    return rv if isinstance(rv, int) and not isinstance(rv, bool) else EXIT_OK


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``knitcap`` console script; returns the exit code (module docstring)."""
    code = _main(argv)
    if code == EXIT_INTERRUPTED:
        _forget_exec_interrupt()
    return code


def _forget_exec_interrupt() -> None:
    """Make an interrupted run end with 130 under ``python -m knitcap`` too.

    CPython (3.11, ``run_eval_code_obj`` in Python/pythonrun.c) remembers a KeyboardInterrupt that
    escaped code run by ``exec`` of a *string*, and after ``python -m``'s module returns, ends the
    process by SIGINT (exit status -2) whatever was caught and returned. SciPy runs ``exec("from
    numpy import *")`` while it is imported, so a Ctrl-C during the imports of a command did this
    (measured: 4 of 6 runs interrupted 0.6 s after the start on a loaded machine). Every such
    ``exec`` starts by forgetting the last one's interrupt, so one that finishes clears it."""
    exec("pass", {})


def _caused_by_interrupt(exc: BaseException) -> bool:
    """Whether ``exc`` was raised from or while handling a KeyboardInterrupt (an extension whose
    initialisation was interrupted raises ImportError("initialization failed") from it)."""
    seen: set[int] = set()
    cur: BaseException | None = exc
    while cur is not None and id(cur) not in seen:
        if isinstance(cur, KeyboardInterrupt):
            return True
        seen.add(id(cur))
        cur = cur.__cause__ or cur.__context__
    return False


def _main(argv: list[str] | None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    debug, args = _debug_requested(args)
    stdout_at_start = _fd_identity(1)

    def trace() -> None:
        if debug:
            traceback.print_exc()

    try:
        try:
            kinds = _exception_types()
        except Exception:  # typer itself cannot be imported: nothing below can work
            trace()
            _say("knitcap: error: internal error: the command-line library (typer) cannot be imported")
            return EXIT_INTERNAL
        from knitcap.cli.app import NoCommand

        try:
            code = _run(args)
            if code == EXIT_INTERRUPTED:  # typer turns Ctrl-C into a silent return of 130
                _say("knitcap: interrupted")
            sys.stdout.flush()
            return code
        except NoCommand as exc:
            _no_command(exc)
            return EXIT_USAGE
        except Interrupted as exc:
            trace()
            detail = _one_line(exc)
            _say(f"knitcap: interrupted{': ' + detail if detail else ''}")
            return EXIT_INTERRUPTED
        except KnitcapError as exc:
            trace()
            _say(f"knitcap: error: {_one_line(exc) or type(exc).__name__}")
            return EXIT_USAGE
        except kinds["usage"] as exc:
            _say(_usage_line(exc))
            return EXIT_USAGE
        except kinds["click"] as exc:
            _say(f"knitcap: error: {_one_line(exc.format_message())}")  # type: ignore[attr-defined]
            return EXIT_USAGE
        except kinds["exit"] as exc:
            cause = exc.__cause__ or exc.__context__
            if isinstance(cause, KeyboardInterrupt):  # typer turns Ctrl-C into Exit(130)
                detail = _one_line(cause)
                _say(f"knitcap: interrupted{': ' + detail if detail else ''}")
                return EXIT_INTERRUPTED
            return int(getattr(exc, "exit_code", 0) or 0)
        except kinds["abort"]:
            _say("knitcap: aborted")
            return EXIT_INTERRUPTED
        except KeyboardInterrupt as exc:
            trace()
            detail = _one_line(exc)
            _say(f"knitcap: interrupted{': ' + detail if detail else ''}")
            return EXIT_INTERRUPTED
        except BrokenPipeError:
            if _stdout_broken():
                _silence_stdout()
                return EXIT_PIPE
            trace()
            _say("knitcap: error: a pipe to another program closed early (broken pipe)")
            return EXIT_USAGE
        except ImportError as exc:
            trace()
            if _caused_by_interrupt(exc):
                _say("knitcap: interrupted")
                return EXIT_INTERRUPTED
            line = _missing_extra(exc)
            if line is None:
                _say(f"knitcap: error: internal error: {type(exc).__name__}: {_one_line(exc)}{_DEBUG_HINT}")
                return EXIT_INTERNAL
            _say(line)
            return EXIT_USAGE
        except OSError as exc:
            trace()
            where = exc.filename if exc.filename is not None else ""
            what = exc.strerror or _one_line(exc) or type(exc).__name__
            _say(f"knitcap: error: {os.fsdecode(where) + ': ' if where != '' else ''}{what}")
            return EXIT_USAGE
        except MemoryError:
            trace()
            _say(
                f"knitcap: error: internal error: out of memory (a size without an upper bound?){_DEBUG_HINT}"
            )
            return EXIT_INTERNAL
        except SystemExit as exc:
            if _stdout_given_up(stdout_at_start):  # typer and rich turn a broken stdout into exit(1)
                _silence_stdout()
                return EXIT_PIPE
            if exc.code is None or isinstance(exc.code, int):
                return int(exc.code or 0)
            _say(f"knitcap: error: {_one_line(exc.code)}")
            return EXIT_USAGE
        except Exception as exc:
            trace()
            if _caused_by_interrupt(exc):
                _say("knitcap: interrupted")
                return EXIT_INTERRUPTED
            _say(f"knitcap: error: internal error: {type(exc).__name__}: {_one_line(exc)}{_DEBUG_HINT}")
            return EXIT_INTERNAL
    except KeyboardInterrupt:  # a second Ctrl-C while the first was being reported
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        _silence_stdout()
        return EXIT_PIPE


_DEBUG_HINT = " (a bug in knitcap: run again with --debug for the traceback, and report it)"


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
