"""``knitcap console``: the operator's console in the browser (paper §VII-C).

Heavy imports (FastAPI, uvicorn, roslibpy, MuJoCo) live inside the command function.
"""

from __future__ import annotations

import ipaddress
import re
import sys
from pathlib import Path
from typing import Any

import typer

from knitcap.checks import check_int, check_positive
from knitcap.cli.app import app
from knitcap.errors import KnitcapError
from knitcap.fileio import output_dir
from knitcap.policy.timing import DEFAULT_DURATION_S

DRIVERS = ("sim", "ros", "command")
TOKEN_CHARS = re.compile(r"[A-Za-z0-9._~-]+")
SPEED_MAX = 1000.0
"""sim: the fastest clock (times real time)."""
SIM_WORLDS = ("cloth", "toy")


def is_loopback(host: str) -> bool:
    """Whether ``host`` names a loopback address (127.0.0.0/8, ::1 or "localhost")."""
    if host.strip().lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def resolve_token(host: str, token: str | None, no_token: bool) -> tuple[str | None, bool]:
    """The token to require (None: none) and whether it was generated. Any address other than
    loopback needs a token; ``--no-token`` with such an address is refused."""
    if token is not None and no_token:
        raise KnitcapError("--token and --no-token exclude each other")
    if token is not None:
        if len(token) < 8 or len(token) > 512:
            raise KnitcapError("--token must be 8 to 512 characters long")
        if not TOKEN_CHARS.fullmatch(token):
            raise KnitcapError(
                "--token may hold only letters, digits and - . _ ~ (it travels in a cookie and an address)"
            )
        return token, False
    if is_loopback(host):
        return None, False
    if no_token:
        raise KnitcapError(
            f"--host {host} is not a loopback address: the console needs a token there "
            "(give --token T, or leave both out to have one generated); --no-token is refused"
        )
    import secrets

    return secrets.token_urlsafe(24), True


def build_driver(
    driver: str,
    *,
    head: Any,
    speed: float,
    sim_world: str,
    out: Path,
    rosbridge: str,
    ros_version: int,
    topics: dict[str, str],
    command: str | None,
    stop_on_slip: bool,
) -> Any:
    """The robot driver the options describe."""
    if driver == "sim":
        from knitcap.worlds.robot.sim import SimDriver

        if sim_world not in SIM_WORLDS:
            raise KnitcapError(f"--sim-world must be one of {', '.join(SIM_WORLDS)}, got {sim_world!r}")
        world = None
        if sim_world == "toy":
            from knitcap.worlds.toy import ToyWorld

            world = ToyWorld.from_params()
        return SimDriver(world, head=head, speed=speed, stop_on_slip=stop_on_slip)
    if driver == "ros":
        from knitcap.worlds.robot.ros import RosDriver, RosTopics

        return RosDriver(rosbridge, ros_version=ros_version, topics=RosTopics(**topics))
    if driver == "command":
        from knitcap.worlds.robot.command import CommandDriver

        if not command:
            raise KnitcapError('--driver command needs --command "PROGRAM ARGS {trajectory}"')
        return CommandDriver(command, out / "trajectories")
    raise KnitcapError(f"--driver must be one of {', '.join(DRIVERS)}, got {driver!r}")


@app.command("console")
def console(
    db: Path = typer.Option(..., "--db", help="SQLite session store (created if missing)."),
    driver: str = typer.Option("sim", "--driver", help="sim | ros | command."),
    head: Path | None = typer.Option(
        None, "--head", help="Head model (knitcap.head/1 JSON); needed by ros, command."
    ),
    host: str = typer.Option("127.0.0.1", "--host", help="Address to listen on (loopback by default)."),
    port: int = typer.Option(8765, "--port", help="TCP port."),
    token: str | None = typer.Option(None, "--token", help="Token every request must carry."),
    no_token: bool = typer.Option(False, "--no-token", help="No token (refused unless --host is loopback)."),
    out: Path | None = typer.Option(
        None, "--out", help="Output folder for exports (default: DB name + -console)."
    ),
    duration: float = typer.Option(
        DEFAULT_DURATION_S, "--duration", help="Duration of a rollout's path (s)."
    ),
    samples: int = typer.Option(100, "--samples", help="Poses per trajectory."),
    speed: float = typer.Option(
        1.0, "--speed", help="sim: clock speed (1 = real time, 10 = ten times faster)."
    ),
    sim_world: str = typer.Option(
        "cloth", "--sim-world", help="sim: cloth (MuJoCo) or toy (fast rehearsal)."
    ),
    stop_on_slip: bool = typer.Option(
        False, "--stop-on-slip", help="sim: stop by itself when the cap slips."
    ),
    rosbridge: str = typer.Option("ws://127.0.0.1:9090", "--rosbridge", help="ros: rosbridge websocket URL."),
    ros_version: int = typer.Option(2, "--ros-version", help="ros: 1 or 2 (message type names, durations)."),
    topic_trajectory: str = typer.Option(
        "/knitcap/trajectory",
        "--topic-trajectory",
        help="ros: trajectory_msgs/MultiDOFJointTrajectory topic.",
    ),
    topic_left_poses: str = typer.Option(
        "/knitcap/left_poses", "--topic-left-poses", help="ros: geometry_msgs/PoseArray of the left hand."
    ),
    topic_right_poses: str = typer.Option(
        "/knitcap/right_poses", "--topic-right-poses", help="ros: geometry_msgs/PoseArray of the right hand."
    ),
    topic_prepare: str = typer.Option(
        "/knitcap/prepare", "--topic-prepare", help="ros: geometry_msgs/PoseArray start poses to move to."
    ),
    topic_progress: str = typer.Option(
        "/knitcap/progress", "--topic-progress", help="ros: std_msgs/Float64 progress (current theta, rad)."
    ),
    topic_status: str = typer.Option(
        "/knitcap/status",
        "--topic-status",
        help="ros: std_msgs/String robot status (ready, done, stopped, error...).",
    ),
    topic_stop: str = typer.Option("/knitcap/stop", "--topic-stop", help="ros: std_msgs/Empty stop topic."),
    command: str | None = typer.Option(
        None,
        "--command",
        help="command: program run per rollout; "
        "{trajectory} is replaced by the trajectory file (else appended).",
    ),
    tls_cert: Path | None = typer.Option(
        None, "--tls-cert", help="Serve HTTPS with this certificate chain (PEM)."
    ),
    tls_key: Path | None = typer.Option(None, "--tls-key", help="The certificate's private key (PEM)."),
    access_log: bool = typer.Option(
        False, "--access-log", help="Log every request on stderr (tokens in addresses are masked)."
    ),
) -> None:
    """Run the operator's console: a web page to run, STOP and label rollouts on the robot."""
    from knitcap.console.bounds import check_duration, check_samples

    check_int("--port", port, 1, 65535)
    check_positive("--speed", speed, SPEED_MAX)
    check_duration(duration, "--duration")
    check_samples(samples, "--samples")
    if driver not in DRIVERS:
        raise KnitcapError(f"--driver must be one of {', '.join(DRIVERS)}, got {driver!r}")
    check_int("--ros-version", ros_version, 1, 2)
    tok, generated = resolve_token(host, token, no_token)
    out_dir = output_dir(out if out is not None else db.with_name(db.stem + "-console"), inputs={"--db": db})
    if head is not None:
        from knitcap.cli.common import read_head

        read_head(head, "--head")  # refused (bad file, wrong units) before the store opens

    from knitcap.console import serve

    serve.check_tls(tls_cert, tls_key)
    sock = serve.bind(host, port)  # before the store is opened: a busy port changes nothing
    try:
        _run(
            sock,
            db=db,
            driver=driver,
            head=head,
            host=host,
            port=port,
            token=tok,
            generated=generated,
            out_dir=out_dir,
            duration=duration,
            samples=samples,
            speed=speed,
            sim_world=sim_world,
            stop_on_slip=stop_on_slip,
            rosbridge=rosbridge,
            ros_version=ros_version,
            topics={
                "trajectory": topic_trajectory,
                "left_poses": topic_left_poses,
                "right_poses": topic_right_poses,
                "prepare": topic_prepare,
                "progress": topic_progress,
                "status": topic_status,
                "stop": topic_stop,
            },
            command=command,
            tls_cert=tls_cert,
            tls_key=tls_key,
            access_log=access_log,
        )
    finally:
        sock.close()


def _run(
    sock: Any,
    *,
    db: Path,
    driver: str,
    head: Path | None,
    host: str,
    port: int,
    token: str | None,
    generated: bool,
    out_dir: Path,
    duration: float,
    samples: int,
    speed: float,
    sim_world: str,
    stop_on_slip: bool,
    rosbridge: str,
    ros_version: int,
    topics: dict[str, str],
    command: str | None,
    tls_cert: Path | None,
    tls_key: Path | None,
    access_log: bool,
) -> None:
    """Open the store and the robot, then serve until a signal (the console closes them)."""
    from knitcap.console import serve
    from knitcap.console.core import Console
    from knitcap.console.server import create_app

    model = None
    if head is not None:
        from knitcap.cli.common import read_head

        model = read_head(head, "--head")
    drv = build_driver(
        driver,
        head=model,
        speed=speed,
        sim_world=sim_world,
        out=out_dir,
        rosbridge=rosbridge,
        ros_version=ros_version,
        topics=topics,
        command=command,
        stop_on_slip=stop_on_slip,
    )
    try:
        con = Console(
            db, drv, head=model, out=out_dir, duration=duration, samples=samples, require_head=driver != "sim"
        )
    except BaseException:
        drv.close()
        raise
    try:
        application = create_app(con, token=token)
        scheme = "https" if tls_cert is not None else "http"
        shown = f"[{host}]" if ":" in host else host
        url = f"{scheme}://{shown}:{port}/"
        print(f"knitcap console: {driver} driver, store {db}, output {out_dir}", file=sys.stderr)
        if tls_cert is None and not is_loopback(host):
            print(
                f"knitcap console: warning: {host} is not loopback and there is no TLS: the token and every "
                "request cross the network in clear text (give --tls-cert and --tls-key)",
                file=sys.stderr,
            )
        if token is None:
            print(f"knitcap console: open {url}", file=sys.stderr, flush=True)
        else:
            where = out_dir / "console-url.txt"
            serve.write_private(f"{url}?token={token}\n", where)
            how = "a token was generated" if generated else "the token of --token"
            print(
                f"knitcap console: open {url} with the address in {where} ({how}; readable by you only)",
                file=sys.stderr,
                flush=True,
            )
        serve.serve(application, sock, tls_cert=tls_cert, tls_key=tls_key, access_log=access_log)
    finally:
        con.close()
    print("knitcap console: stopped (the robot is stopped, the store closed)", file=sys.stderr)
