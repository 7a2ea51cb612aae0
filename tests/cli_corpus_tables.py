"""The CLI corpus: bad inputs for every command, generated from tables (issue 12).

* Typed rows, from each command's own signature: every integer option gets a non-number, a
  fraction, "1e23" and +-10^20 (no option of knitcap takes such a count or seed); every float
  option NaN and +-infinity (no value of knitcap may be non-finite).
* Hand-written rows for what the issue lists: usage errors, outputs over inputs, unwritable
  outputs, formats, units, numbers out of range, damaged / foreign / read-only stores.

Each row starts from a *valid* invocation of its command (``BASES``), so that only the bad value
is wrong: a command that accepts it runs (and is caught by its ``started`` pattern or its
timeout) instead of failing for another reason.
"""

from __future__ import annotations

import typing
from collections.abc import Iterator
from pathlib import Path

from cli_corpus_harness import Case

CONTROLS = "0.9,0.8,0.7,0.7,0.8,0.9"

# command -> (argv of a valid, quick invocation, the fixture files it reads, its "started" pattern)
BASES: dict[str, tuple[tuple[str, ...], tuple[str, ...], str | None]] = {
    "trajectory": (("--head", "head.json", "--controls", CONTROLS, "--out", "t.json"), ("head.json",), None),
    "render-depth": (("--mannequin", "--out", "c.ply"), (), None),
    "fit-head": (
        (
            "cloud.ply",
            "--out",
            "h.json",
            "--generations",
            "3",
            "--max-generations",
            "3",
            "--max-points",
            "300",
        ),
        ("cloud.ply",),
        None,
    ),
    "learn": (
        ("--db", "s.sqlite", "--world", "toy", "--seed", "1", "--max-rollouts", "12", "--json"),
        (),
        None,
    ),
    "rollout": (("--world", "toy", "--controls", "0.7,0.8,0.6,0.8,0.6,0.7", "--seed", "1"), (), None),
    "sessions list": (("--db", "store.sqlite"), ("store.sqlite",), None),
    "sessions show": (("1", "--db", "store.sqlite"), ("store.sqlite",), None),
    "sessions export": (("1", "--db", "store.sqlite", "--out", "r.csv"), ("store.sqlite",), None),
    "plot session": (("1", "--db", "store.sqlite", "--out", "p.png"), ("store.sqlite",), None),
    "study head-fit": (
        ("--no-scan", "--trials", "2", "--generations", "2", "--max-generations", "2", "--out", "hf"),
        (),
        None,
    ),
    "study hyperparams": (
        ("--panel", "a", "--sessions", "2", "--max-rollouts", "20", "--out", "hp"),
        (),
        "fig8 sessions",
    ),
    "study toy-surrogates": (("--out", "ts/ts", "--sessions", "2", "--surrogates", "none"), (), None),
    "study learners": (
        ("--out", "lf", "--worlds", "1", "--sessions", "1", "--learners", "paper", "--max-rollouts", "9"),
        (),
        None,
    ),
    "study learners-toy": (
        ("--out", "lt", "--figures", "lt", "--headline", "2", "--robustness", "2", "--workers", "1"),
        (),
        None,
    ),
    "console": (
        ("--db", "c.sqlite", "--driver", "sim", "--sim-world", "toy", "--port", "{port}"),
        (),
        "knitcap console: open",
    ),
    "demo": (("--out", "d", "--max-rollouts", "2"), (), r"\[\d+/\d+\]"),
    # the cloth studies (knitcap/cli/study_cloth_cmd.py): a quick valid run each; "started" is
    # the progress bar of the first task
    "study cloth-outcome-map": (
        ("--out", "om", "--trials", "1", "--phis", "0.3", "--workers", "1", "--deterministic"),
        (),
        "cloth outcome map",
    ),
    "study cloth-learners": (
        (
            "--out",
            "cl",
            "--learners",
            "none",
            "--sessions",
            "1",
            "--max-rollouts",
            "2",
            "--trials",
            "1",
            "--workers",
            "1",
            "--deterministic",
        ),
        (),
        "cloth learners",
    ),
    "study cloth-evaluate": (
        ("--controls", CONTROLS, "--trials", "1", "--workers", "1", "--deterministic"),
        (),
        "cloth evaluation",
    ),
    "study cloth-uncover": (
        (
            "--out",
            "cu",
            "--controls",
            CONTROLS,
            "--search-trials",
            "1",
            "--eval-trials",
            "1",
            "--attempts",
            "1",
            "--angles",
            "0",
            "--lengths",
            "0.06",
            "--speeds",
            "0.1",
            "--workers",
            "1",
            "--deterministic",
        ),
        (),
        "uncover search",
    ),
    "study cloth-transfer": (
        ("--out", "ct", "--controls", CONTROLS, "--trials", "1", "--workers", "1", "--deterministic"),
        (),
        "cloth transfer",
    ),
    "study cloth-perception": (("--out", "p.json", "--trials", "2"), (), None),
}

SETUP_OF = {"console": ("freeport",)}

INT_VALUES = (("abc", "usage"), ("99999999999999999999", "value"), ("-99999999999999999999", "value"))
SEED_VALUES = (("1.5", "usage"), ("1e23", "usage"))  # the parser's answers: tried on the seeds only
FLOAT_VALUES = (("abc", "usage"), ("nan", "value"), ("inf", "value"), ("-inf", "value"))


def _click_commands() -> dict[str, typing.Any]:
    """Command path -> its click command, as typer built it (options derived at run time included)."""
    import typer

    from knitcap.cli import build_app

    out: dict[str, typing.Any] = {}

    def walk(c: typing.Any, path: list[str]) -> None:
        subs = getattr(c, "commands", None)
        if subs:
            for name, sub in subs.items():
                walk(sub, [*path, name])
        elif path:
            out[" ".join(path)] = c

    walk(typer.main.get_command(build_app()), [])
    return out


def _kind(param: typing.Any) -> str | None:
    """ "int" or "float" for a number option, else None (typer's own types, or click's)."""
    name = getattr(getattr(param, "type", None), "name", None)
    if name in ("integer", "float"):
        return "int" if name == "integer" else "float"
    ann = getattr(getattr(param, "type_descriptor", None), "annotation", None)
    args = set(typing.get_args(ann)) - {type(None)} or {ann}
    return {frozenset({int}): "int", frozenset({float}): "float"}.get(frozenset(args))


def command_paths() -> list[str]:
    """Every command ``knitcap --help`` leads to."""
    return sorted(_click_commands())


def typed_options() -> dict[str, list[tuple[str, str]]]:
    """Command -> [(its option, "int" | "float")] from the command as built."""
    result: dict[str, list[tuple[str, str]]] = {}
    for command, cmd in _click_commands().items():
        opts = []
        for p in cmd.params:
            if getattr(p, "param_type_name", "") != "option" or getattr(p, "is_flag", False):
                continue
            kind = _kind(p)
            longs = [d for d in p.opts if d.startswith("--")] or list(p.opts)
            if kind is not None and longs:
                opts.append((longs[0], kind))
        result[command] = opts
    return result


def _with(command: str, extra: tuple[str, ...]) -> tuple[str, ...]:
    """The command's base argv with ``extra`` (an option of the base given again replaces it)."""
    base = list(BASES[command][0])
    for opt in extra:
        if opt.startswith("--") and opt in base:
            j = base.index(opt)
            flag = j + 1 >= len(base) or base[j + 1].startswith("--")
            del base[j : j + (1 if flag else 2)]
    return (*command.split(), *base, *extra)


def row(
    command: str,
    label: str,
    extra: tuple[str, ...] = (),
    *,
    argv: tuple[str, ...] | None = None,
    files: tuple[str, ...] = (),
    setup: tuple[str, ...] = (),
    kind: str = "value",
    needle: str | None = None,
    mode: str = "fork",
    env: tuple[tuple[str, str | None], ...] = (),
    timeout: float = 20.0,
) -> Case:
    """A case: the base invocation plus ``extra`` (or exactly ``argv``)."""
    base_files = BASES[command][1] if command in BASES else ()
    full = argv if argv is not None else _with(command, extra)
    return Case(
        command=command,
        label=label,
        argv=full,
        files=tuple(dict.fromkeys(base_files + files)),
        setup=SETUP_OF.get(command, ()) + setup,
        kind=kind,
        needle=needle,
        mode=mode,
        env=env,
        started=BASES[command][2] if command in BASES else None,
        timeout=timeout,
    )


# -- typed rows ----------------------------------------------------------------------------------
def typed_rows() -> Iterator[Case]:
    for command, opts in typed_options().items():
        for opt, kind in opts:
            values = FLOAT_VALUES if kind == "float" else INT_VALUES + (SEED_VALUES if "seed" in opt else ())
            for value, expect in values:
                yield row(command, f"{opt} {value}", (opt, value), kind=expect, needle=opt.lstrip("-"))


# -- usage ---------------------------------------------------------------------------------------
def usage_rows() -> Iterator[Case]:
    yield Case("knitcap", "no arguments", (), kind="usage", mode="exec")
    yield Case("knitcap", "unknown option", ("--bogus",), kind="usage", needle="--bogus")
    yield Case("knitcap", "unknown command", ("frobnicate",), kind="usage", needle="frobnicate")
    for group in ("sessions", "study", "plot"):
        yield Case(group, "no command", (group,), kind="usage")
        yield Case(group, "unknown command", (group, "frobnicate"), kind="usage", needle="frobnicate")
    for command in BASES:
        yield row(command, "unknown option", ("--bogus", "1"), kind="usage", needle="--bogus")
    yield Case("trajectory", "no arguments", ("trajectory",), kind="usage")
    yield row(
        "trajectory",
        "missing --controls",
        argv=("trajectory", "--head", "head.json", "--out", "t.json"),
        kind="usage",
        needle="--controls",
    )
    yield row("trajectory", "extra argument", ("extra",), kind="usage", needle="extra")
    yield Case("fit-head", "missing CLOUD", ("fit-head", "--out", "h.json"), kind="usage", needle="cloud")
    yield row("learn", "missing --db", argv=("learn", "--world", "toy"), kind="usage", needle="--db")
    yield Case("sessions export", "missing ID", ("sessions", "export"), kind="usage")
    yield row(
        "sessions export",
        "missing --out",
        argv=("sessions", "export", "1", "--db", "store.sqlite"),
        kind="usage",
        needle="--out",
    )
    yield row("sessions export", "--format bogus", ("--format", "bogus"), needle="format")
    yield row("trajectory", "--format bogus", ("--format", "bogus"), needle="format")
    yield Case(
        "rollout", "missing --controls", ("rollout", "--world", "toy"), kind="usage", needle="--controls"
    )
    yield Case("console", "missing --db", ("console",), kind="usage", needle="--db")
    yield Case(
        "plot session",
        "missing --out",
        ("plot", "session", "1", "--db", "store.sqlite"),
        files=("store.sqlite",),
        kind="usage",
        needle="--out",
    )


# -- outputs over inputs -------------------------------------------------------------------------
def over_input_rows() -> Iterator[Case]:
    same = "same file"
    yield row("sessions export", "--out the store", ("--out", "store.sqlite", "--format", "csv"), needle=same)
    yield row("sessions export", "--out the store (no --format)", ("--out", "store.sqlite"), needle=same)
    yield row(
        "sessions export",
        "--out the store's -wal",
        ("--out", "store.sqlite-wal", "--format", "csv"),
        needle=same,
    )
    yield row(
        "sessions export",
        "--out a symlink to the store",
        ("--out", "l.csv"),
        setup=("symlink:l.csv=store.sqlite",),
        needle=same,
    )
    yield row(
        "sessions export",
        "--out a hard link to the store",
        ("--out", "h.csv"),
        setup=("hardlink:h.csv=store.sqlite",),
        needle=same,
    )
    yield row("plot session", "--out the store", ("--out", "store.sqlite"), needle=same)
    yield row(
        "plot session",
        "--out a symlink to the store",
        ("--out", "l.png"),
        setup=("symlink:l.png=store.sqlite",),
        needle=same,
    )
    yield row("fit-head", "--out the cloud", ("--out", "cloud.ply"))
    yield row(
        "fit-head",
        "--out a symlink to the cloud",
        ("--out", "l.json"),
        setup=("symlink:l.json=cloud.ply",),
        needle=same,
    )
    yield row("fit-head", "--history the cloud", ("--history", "cloud.ply"))
    yield row("fit-head", "--plot the cloud", ("--plot", "cloud.ply"))
    yield row(
        "fit-head",
        "--history a hard link to the cloud",
        ("--history", "h.csv"),
        setup=("hardlink:h.csv=cloud.ply",),
        needle=same,
    )
    yield row("fit-head", "--plot == --history", ("--plot", "x.png", "--history", "x.png"))
    yield row("trajectory", "--out the head", ("--out", "head.json"), needle=same)
    yield row(
        "trajectory",
        "--out a symlink to the head",
        ("--out", "l.json"),
        setup=("symlink:l.json=head.json",),
        needle=same,
    )
    yield row("trajectory", "--plot the head", ("--plot", "head.json"))
    yield row(
        "trajectory",
        "--plot a symlink to the head",
        ("--plot", "l.png"),
        setup=("symlink:l.png=head.json",),
        needle=same,
    )
    yield row(
        "render-depth",
        "--out the mesh",
        argv=("render-depth", "mesh.ply", "--out", "mesh.ply"),
        files=("mesh.ply",),
        needle=same,
    )
    yield row(
        "render-depth",
        "--out a hard link to the mesh",
        argv=("render-depth", "mesh.ply", "--out", "h.ply"),
        files=("mesh.ply",),
        setup=("hardlink:h.ply=mesh.ply",),
        needle=same,
    )
    yield row(
        "rollout",
        "--video a symlink to the head",
        ("--world", "cloth", "--head", "head.json", "--video", "l.gif"),
        files=("head.json",),
        setup=("symlink:l.gif=head.json",),
        needle=same,
    )
    yield row("learn", "--db a head file", ("--db", "head.json"), files=("head.json",), needle="head.json")
    yield row("learn", "--db a cloud", ("--db", "cloud.ply"), files=("cloud.ply",), needle="cloud.ply")
    yield row("console", "--db a head file", ("--db", "head.json"), files=("head.json",), needle="head.json")
    yield row(
        "study head-fit", "--out a file", ("--out", "head.json"), files=("head.json",), needle="head.json"
    )
    yield row(
        "study hyperparams", "--out a file", ("--out", "head.json"), files=("head.json",), needle="head.json"
    )
    yield row("demo", "--out a file", ("--out", "head.json"), files=("head.json",), needle="head.json")


# -- unwritable outputs --------------------------------------------------------------------------
FILE_OUTPUTS = (  # command, option, a valid name for it, extra argv it needs
    ("sessions export", "--out", "r.csv", ()),
    ("plot session", "--out", "p.png", ()),
    ("fit-head", "--out", "h.json", ()),
    ("fit-head", "--plot", "p.png", ()),
    ("fit-head", "--history", "h.csv", ()),
    ("render-depth", "--out", "c.ply", ()),
    ("trajectory", "--out", "t.json", ()),
    ("trajectory", "--plot", "p.png", ()),
    ("rollout", "--video", "v.gif", ("--world", "cloth")),
    ("study cloth-perception", "--out", "p.json", ()),
)
DIR_OUTPUTS = (
    ("study head-fit", "--out"),
    ("study toy-surrogates", "--out"),
    ("study hyperparams", "--out"),
    ("demo", "--out"),
    ("console", "--out"),
    ("study cloth-outcome-map", "--out"),
    ("study cloth-learners", "--out"),
    ("study cloth-evaluate", "--out"),
    ("study cloth-uncover", "--out"),
    ("study cloth-transfer", "--out"),
)


def unwritable_rows() -> Iterator[Case]:
    for command, opt, name, extra in FILE_OUTPUTS:
        yield row(
            command, f"{opt} a directory", (*extra, opt, "outdir"), setup=("mkdir:outdir",), needle="outdir"
        )
        yield row(
            command,
            f"{opt} under a file",
            (*extra, opt, f"afile/{name}"),
            setup=("write:afile=x",),
            needle="afile",
        )
        yield row(
            command,
            f"{opt} in a read-only folder",
            (*extra, opt, f"ro/{name}"),
            setup=("rodir:ro",),
            mode="unprivileged",
            needle="ro",
        )
        yield row(command, f"{opt} in /proc", (*extra, opt, f"/proc/knitcap-corpus/{name}"), needle="/proc")
        yield row(command, f"{opt} an empty name", (*extra, opt, ""), needle=opt)
    for command, opt in DIR_OUTPUTS:
        yield row(
            command, f"{opt} under a file", (opt, "afile/sub"), setup=("write:afile=x",), needle="afile"
        )
        yield row(
            command,
            f"{opt} in a read-only folder",
            (opt, "ro/sub"),
            setup=("rodir:ro",),
            mode="unprivileged",
            needle="ro",
        )
        yield row(command, f"{opt} in /proc", (opt, "/proc/knitcap-corpus"), needle="/proc")
    yield row(
        "learn",
        "--db in a read-only folder",
        ("--db", "ro/s.sqlite"),
        setup=("rodir:ro",),
        mode="unprivileged",
        needle="ro",
    )
    yield row(
        "learn", "--db under a file", ("--db", "afile/s.sqlite"), setup=("write:afile=x",), needle="afile"
    )


# -- formats -------------------------------------------------------------------------------------
def format_rows() -> Iterator[Case]:
    yield row("sessions export", "--out x.txt without --format", ("--out", "x.txt"), needle="x.txt")
    yield row(
        "sessions export",
        "--format json --out x.parquet",
        ("--format", "json", "--out", "x.parquet"),
        needle="parquet",
    )
    yield row(
        "sessions export", "--format csv --out x.json", ("--format", "csv", "--out", "x.json"), needle="json"
    )
    yield row(
        "sessions export", "--out - --format parquet", ("--out", "-", "--format", "parquet"), needle="parquet"
    )
    yield row("plot session", "--out p.txt", ("--out", "p.txt"), needle="p.txt")
    yield row("plot session", "--out p.csv", ("--out", "p.csv"), needle="p.csv")
    yield row("plot session", "--out -", ("--out", "-"), needle="-")
    yield row("trajectory", "--format npz --out t.json", ("--format", "npz", "--out", "t.json"), needle="npz")
    yield row("trajectory", "--format csv --out t.npz", ("--format", "csv", "--out", "t.npz"), needle="csv")
    yield row("trajectory", "--out t.txt without --format", ("--out", "t.txt"), needle="t.txt")
    yield row("trajectory", "--out - --format npz", ("--out", "-", "--format", "npz"), needle="npz")
    yield row("trajectory", "--plot p.txt", ("--plot", "p.txt"), needle="p.txt")
    yield row("render-depth", "--out c.txt", ("--out", "c.json"), needle="c.json")
    yield row("render-depth", "--out -", ("--out", "-"), needle="-")
    yield row("fit-head", "--plot p.txt", ("--plot", "p.txt"), needle="p.txt")
    yield row("fit-head", "--history h.png", ("--history", "h.png"), needle="h.png")
    yield row("fit-head", "--out -", ("--out", "-"))
    yield row("rollout", "--video v.txt", ("--world", "cloth", "--video", "v.txt"), needle="v.txt")
    yield row("rollout", "--video with the toy world", ("--video", "v.gif"), needle="video")


# -- units ---------------------------------------------------------------------------------------
def units_rows() -> Iterator[Case]:
    for command in ("trajectory", "rollout", "learn"):
        w = () if command == "trajectory" else ("--world", "cloth")  # the worlds that read a head
        yield row(
            command,
            "--head of a 200 m head (mm numbers, no units)",
            (*w, "--head", "head_huge.json"),
            files=("head_huge.json",),
            needle="head_huge.json",
        )
        yield row(
            command,
            "--head with NaN semi-axes",
            (*w, "--head", "head_nan.json"),
            files=("head_nan.json",),
            needle="head_nan.json",
        )
        yield row(
            command,
            "--head garbage",
            (*w, "--head", "garbage.bin"),
            files=("garbage.bin",),
            needle="garbage.bin",
        )
        yield row(
            command,
            "--head another schema",
            (*w, "--head", "text.json"),
            files=("text.json",),
            needle="text.json",
        )
        yield row(command, "--head missing", (*w, "--head", "nothere.json"), needle="nothere.json")
        yield row(
            command, "--head a directory", (*w, "--head", "outdir"), setup=("mkdir:outdir",), needle="outdir"
        )
        yield row(
            command,
            "--head a FIFO",
            (*w, "--head", "ff.json"),
            setup=("fifo:ff.json",),
            needle="ff.json",
            timeout=15,
        )
    yield row(
        "console",
        "--head of a 200 m head",
        ("--head", "head_huge.json"),
        files=("head_huge.json",),
        needle="head_huge.json",
    )
    yield row(
        "learn",
        "--policy-head of a 200 m head",
        ("--world", "cloth", "--policy-head", "head_huge.json"),
        files=("head_huge.json",),
        needle="head_huge.json",
    )
    for scale in ("1000", "0.001", "1e300", "0", "-1"):
        yield row("render-depth", f"--scale {scale}", ("--scale", scale), needle="scale")
    yield row("fit-head", "--units km", ("--units", "km"), needle="units")


# -- numbers -------------------------------------------------------------------------------------
NUMBER_ROWS: tuple[tuple[str, tuple[str, ...], str], ...] = (
    ("learn", ("--seed", "-1"), "seed"),
    ("learn", ("--seed", "4294967296"), "seed"),
    ("learn", ("--n-controls", "3"), "n-controls"),
    ("learn", ("--n-controls", "100000"), "n-controls"),
    ("learn", ("--lambda", "0"), "lambda"),
    ("learn", ("--lambda", "1000000000"), "lambda"),
    ("learn", ("--lambda-pre", "1000000000"), "lambda"),
    ("learn", ("--lambda-pre", "0"), "lambda"),
    ("learn", ("--k", "0"), "k"),
    ("learn", ("--replace-fraction", "2"), "replace"),
    ("learn", ("--replace-fraction", "-0.1"), "replace"),
    ("learn", ("--sigma0", "0"), "sigma0"),
    ("learn", ("--sigma0", "-1"), "sigma0"),
    ("learn", ("--sigma0", "1e300"), "sigma0"),
    ("learn", ("--c-contact", "2"), "c"),
    ("learn", ("--c-contact", "-1"), "c"),
    ("learn", ("--max-rollouts", "0"), "rollouts"),
    ("learn", ("--max-rollouts", "1000000000000"), "rollouts"),
    ("learn", ("--pace", "-1"), "pace"),
    ("learn", ("--world", "moon"), "world"),
    ("learn", ("--surrogate", "magic"), "surrogate"),
    ("fit-head", ("--generations", "0"), "generations"),
    ("fit-head", ("--generations", "1000000000000"), "generations"),
    ("fit-head", ("--max-generations", "0"), "max-generations"),
    ("fit-head", ("--generations", "100", "--max-generations", "50"), "max-generations"),
    ("fit-head", ("--popsize", "1"), "popsize"),
    ("fit-head", ("--popsize", "1000000000"), "popsize"),
    ("fit-head", ("--max-points", "-1"), "points"),
    ("fit-head", ("--outline-weight", "-1"), "outline-weight"),
    ("fit-head", ("--outline-weight", "1e9"), "outline-weight"),
    ("fit-head", ("--back", "paper", "--outline-weight", "0.1"), "outline-weight"),
    ("fit-head", ("--back", "contour"), "back"),
    ("fit-head", ("--max-points", "0"), "points"),
    ("fit-head", ("--max-points", "1000000000000"), "points"),
    ("fit-head", ("--seed", "-1"), "seed"),
    ("fit-head", ("--up", "q"), "up"),
    ("fit-head", ("--roi", "1,2,3"), "roi"),
    ("fit-head", ("--roi", "nan,1,0,1,0,1"), "roi"),
    ("fit-head", ("--viewpoint", "a,b,c"), "viewpoint"),
    ("render-depth", ("--yaw", "1e300"), "yaw"),
    ("render-depth", ("--distance", "-1"), "distance"),
    ("render-depth", ("--distance", "0"), "distance"),
    ("render-depth", ("--distance", "1e300"), "distance"),
    ("render-depth", ("--elevation", "1000"), "elevation"),
    ("render-depth", ("--seed", "-1"), "seed"),
    ("render-depth", ("--head-position", "1,2"), "position"),
    ("render-depth", ("--head-position", "nan,0,0"), "position"),
    ("render-depth", ("--mesh-up", "q"), "up"),
    ("trajectory", ("--samples", "1"), "samples"),
    ("trajectory", ("--samples", "100000000"), "samples"),
    ("trajectory", ("--duration", "0"), "duration"),
    ("trajectory", ("--duration", "-1"), "duration"),
    ("trajectory", ("--delta", "-1"), "delta"),
    ("trajectory", ("--delta", "10"), "delta"),
    ("trajectory", ("--controls", ""), "control"),
    ("trajectory", ("--controls", "0.9,0.8"), "control"),
    ("trajectory", ("--controls", "nan,0.8,0.7,0.7"), "control"),
    ("trajectory", ("--controls", "9,9,9,9"), "control"),
    ("trajectory", ("--ros-version", "3", "--format", "ros"), "ros"),
    ("rollout", ("--seed", "-1"), "seed"),
    ("rollout", ("--seed", "4294967296"), "seed"),
    ("rollout", ("--world", "moon"), "world"),
    ("rollout", ("--controls", "abc"), "control"),
    ("rollout", ("--controls", "9,9,9,9"), "control"),
    ("study head-fit", ("--trials", "0"), "trials"),
    ("study head-fit", ("--trials", "1000000000"), "trials"),
    ("study head-fit", ("--generations", "0"), "generations"),
    ("study head-fit", ("--max-generations", "5000"), "max-generations"),
    ("study head-fit", ("--generations", "30", "--max-generations", "20"), "max-generations"),
    ("study head-fit", ("--seed", "-1"), "seed"),
    ("study head-fit", ("--max-points", "-1"), "points"),
    ("study head-fit", ("--back", "silhouette", "--outline-weight", "0.2"), "outline-weight"),
    ("study head-fit", ("--scan", "nothere.glb"), "nothere.glb"),
    ("study hyperparams", ("--panel", "z"), "panel"),
    ("study hyperparams", ("--sessions", "0"), "sessions"),
    ("study hyperparams", ("--sessions", "1000000000"), "sessions"),
    ("study hyperparams", ("--max-rollouts", "0"), "rollouts"),
    ("study hyperparams", ("--engine", "foo"), "engine"),
    ("study hyperparams", ("--seed", "-1"), "seed"),
    ("study hyperparams", ("--workers", "-1"), "workers"),
    ("study hyperparams", ("--workers", "100000"), "workers"),
    ("study hyperparams", ("--scheduler", "not a url"), "scheduler"),
    ("study toy-surrogates", ("--sessions", "0"), "sessions"),
    ("study toy-surrogates", ("--sessions", "1000000000"), "sessions"),
    ("study toy-surrogates", ("--seed0", "-1"), "seed"),
    ("study toy-surrogates", ("--n-controls", "3"), "n-controls"),
    ("study toy-surrogates", ("--surrogates", "magic"), "surrogate"),
    ("study toy-surrogates", ("--half-width", "nan"), "half-width"),
    ("study toy-surrogates", ("--half-width", "-1"), "half-width"),
    ("study toy-surrogates", ("--sigma-delay", "-1"), "sigma-delay"),
    ("console", ("--port", "0"), "port"),
    ("console", ("--port", "70000"), "port"),
    ("console", ("--speed", "0"), "speed"),
    ("console", ("--duration", "0"), "duration"),
    ("console", ("--samples", "1"), "samples"),
    ("console", ("--driver", "foo"), "driver"),
    ("console", ("--sim-world", "foo"), "sim-world"),
    ("console", ("--host", "0.0.0.0", "--no-token"), "token"),
    ("console", ("--token", "short"), "token"),
    ("console", ("--driver", "command"), "command"),
    ("demo", ("--seed", "-1"), "seed"),
    ("demo", ("--workers", "-1"), "workers"),
    ("demo", ("--max-rollouts", "0"), "rollouts"),
)


def number_rows() -> Iterator[Case]:
    for command, extra, needle in NUMBER_ROWS:
        yield row(command, " ".join(extra) if all(extra) else f"{extra[0]} ''", extra, needle=needle)
    yield row("console", "--port in use", ("--port", "{port}"), setup=("busyport",), needle="port")


# -- sessions ids ---------------------------------------------------------------------------------
def ref_rows() -> Iterator[Case]:
    for command in ("sessions show", "sessions export", "plot session"):
        for ref in ("abc", "0", "999", "9223372036854775808", "99999999999999999999", "1.5", " "):
            base = list(BASES[command][0])
            base[0] = ref
            yield row(command, f"ID {ref!r}", argv=(*command.split(), *base), needle="session")
        base = list(BASES[command][0])
        base[0] = "latest"
        yield row(
            command,
            "latest of an empty store",
            argv=(*command.split(), *base),
            setup=("emptystore",),
            needle="no sessions",
        )
    yield row(
        "learn",
        "--resume 999",
        argv=("learn", "--db", "store.sqlite", "--resume", "999"),
        files=("store.sqlite",),
        needle="999",
    )
    yield row(
        "learn",
        "--resume abc",
        argv=("learn", "--db", "store.sqlite", "--resume", "abc"),
        files=("store.sqlite",),
        needle="abc",
    )
    yield row(
        "learn",
        "--resume with --seed",
        argv=("learn", "--db", "store.sqlite", "--resume", "2", "--seed", "5"),
        files=("store.sqlite",),
        needle="--seed",
    )
    yield row(
        "learn",
        "--resume of a missing store",
        argv=("learn", "--db", "none.sqlite", "--resume", "1"),
        needle="none.sqlite",
    )


# -- stores --------------------------------------------------------------------------------------
READERS = {  # command -> argv with the store as {db}
    "sessions list": ("sessions", "list", "--db", "{db}"),
    "sessions show": ("sessions", "show", "1", "--db", "{db}"),
    "sessions export": ("sessions", "export", "1", "--db", "{db}", "--out", "r.csv"),
    "plot session": ("plot", "session", "1", "--db", "{db}", "--out", "p.png"),
}
WRITERS = {
    "learn": ("learn", "--db", "{db}", "--resume", "2", "--json"),
}
DAMAGES = (  # label, SQL applied to the copy of the store (both sessions: every row of the table)
    ("sessions.config bad JSON", "UPDATE sessions SET config = '{bad'"),
    ("sessions.world_params not JSON", "UPDATE sessions SET world_params = 'not json'"),
    ("sessions.world_details a list", "UPDATE sessions SET world_details = '[]'"),
    ("sessions.result bad JSON", "UPDATE sessions SET result = '{' WHERE result IS NOT NULL"),
    ("generations.mean null", "UPDATE generations SET mean = 'null'"),
    ("generations.mean a string", "UPDATE generations SET mean = '\"abc\"'"),
    ("generations.mean with text", "UPDATE generations SET mean = '[1, \"x\", 2]'"),
    ("generations.mean NaN", "UPDATE generations SET mean = '[NaN, 1]'"),
    ("generations.sigma text", "UPDATE generations SET sigma = 'abc'"),
    ("generations.told_f bad JSON", "UPDATE generations SET told_f = '{'"),
    ("generations.info a number", "UPDATE generations SET info = '5'"),
    ("rollouts.controls null", "UPDATE rollouts SET controls = 'null'"),
    ("rollouts.controls truncated", "UPDATE rollouts SET controls = '[1,'"),
    ("rollouts.f text", "UPDATE rollouts SET f = 'abc' WHERE status = 'done'"),
    ("rollouts.details bad JSON", "UPDATE rollouts SET details = '{' WHERE status = 'done'"),
    ("rollouts.seed text", "UPDATE rollouts SET seed = 'xyz'"),
)


def _store_case(command: str, label: str, argv: tuple[str, ...], db: str, **kw: typing.Any) -> Case:
    files = kw.pop("files", ())
    return Case(command, label, tuple(a.replace("{db}", db) for a in argv), files=files, **kw)


def store_rows() -> Iterator[Case]:
    bad_files = (
        ("missing", "nothere.sqlite", (), ()),
        ("a directory", "outdir", (), ("mkdir:outdir",)),
        ("empty file", "empty.txt", ("empty.txt",), ()),
        ("garbage", "garbage.bin", ("garbage.bin",), ()),
        ("a head file", "head.json", ("head.json",), ()),
        ("a FIFO", "ff.sqlite", (), ("fifo:ff.sqlite",)),
        ("/dev/null", "/dev/null", (), ()),
        ("truncated", "store.sqlite", ("store.sqlite",), ("truncate:store.sqlite",)),
        (
            "foreign SQLite",
            "store.sqlite",
            ("store.sqlite",),
            ("sql:store.sqlite:PRAGMA application_id = 7",),
        ),
        ("newer schema", "store.sqlite", ("store.sqlite",), ("sql:store.sqlite:PRAGMA user_version = 99",)),
    )
    for command, argv in {**READERS, **WRITERS}.items():
        pre = "--resume 2, " if command in WRITERS else ""
        for label, db, files, setup in bad_files:
            yield _store_case(command, f"{pre}--db {label}", argv, db, files=files, setup=setup, timeout=15)
        for label, sql in DAMAGES:
            if command in WRITERS and "result" in label:
                continue  # only session 1 (finished) has a result; the writer resumes session 2
            yield _store_case(
                command,
                f"{pre}damaged: {label}",
                argv,
                "store.sqlite",
                files=("store.sqlite",),
                setup=(f"sql:store.sqlite:{sql}",),
                needle="session",
            )
        yield _store_case(
            command,
            f"{pre}damaged, with a killed writer's -wal",
            argv,
            "store.sqlite",
            files=("store.sqlite",),
            setup=("sql:store.sqlite:UPDATE generations SET mean = 'null'", "walify:store.sqlite"),
            needle="session",
        )
    for label, sql in DAMAGES[:4]:  # what the console reads of every session: the sessions table
        yield Case(
            "console",
            f"damaged: {label}",
            ("console", "--db", "store.sqlite", "--driver", "sim", "--sim-world", "toy", "--port", "{port}"),
            files=("store.sqlite",),
            setup=("freeport", f"sql:store.sqlite:{sql}"),
            needle="session",
            started=BASES["console"][2],
        )


def all_cases() -> list[Case]:
    """Every case of the corpus (ids unique)."""
    cases = [
        *usage_rows(),
        *typed_rows(),
        *over_input_rows(),
        *unwritable_rows(),
        *format_rows(),
        *units_rows(),
        *number_rows(),
        *ref_rows(),
        *store_rows(),
    ]
    seen: dict[str, Case] = {}
    for c in cases:
        if c.id in seen:
            raise ValueError(f"duplicate corpus case id {c.id!r}")
        seen[c.id] = c
    return cases


if __name__ == "__main__":  # list the cases
    for c in all_cases():
        print(c.id, "::", " ".join(c.argv))
    print(len(all_cases()), "cases", Path(__file__).name)
