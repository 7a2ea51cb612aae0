"""Serving the console: the listening socket, TLS, the logs (``knitcap console``).

* :func:`bind` opens the listening socket before anything else (before the store is opened), so
  a port in use is one :class:`~knitcap.errors.KnitcapError` line (exit code 2), not uvicorn's
  own lines and exit code 3;
* :func:`check_tls` loads ``--tls-cert``/``--tls-key`` once to refuse a bad pair with one line;
  uvicorn then serves HTTPS with them;
* :func:`serve` runs uvicorn on that socket; the access log (``--access-log``) has every token
  in a query string replaced by ``***`` (:class:`~knitcap.console.security.RedactToken`).
* :func:`write_private` writes a file only its owner can read (the address with a generated token).
"""

from __future__ import annotations

import errno
import logging
import os
import signal
import socket
import ssl
import threading
from pathlib import Path
from typing import Any

from knitcap.console.security import RedactToken
from knitcap.errors import KnitcapError


def bind(host: str, port: int) -> socket.socket:
    """A TCP socket bound to (host, port), not yet listening; a port in use, an address that is
    not this machine's or a name that does not resolve is one :class:`KnitcapError`."""
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
    except (socket.gaierror, UnicodeError) as exc:
        raise KnitcapError(f"--host {host}: the name does not resolve ({exc})") from None
    family, kind, proto, _, address = infos[0]
    sock = socket.socket(family, kind, proto)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        if family == socket.AF_INET6:
            sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_V6ONLY, 1)
        sock.bind(address)
    except OSError as exc:
        sock.close()
        if exc.errno == errno.EADDRINUSE:
            raise KnitcapError(
                f"port {port} on {host} is in use (another console?): stop it, or choose another --port"
            ) from None
        if exc.errno == errno.EACCES:
            raise KnitcapError(
                f"cannot listen on {host}:{port}: permission denied (ports below 1024 need root)"
            ) from None
        if exc.errno == errno.EADDRNOTAVAIL:
            raise KnitcapError(f"--host {host} is not an address of this machine") from None
        raise KnitcapError(f"cannot listen on {host}:{port}: {exc.strerror or exc}") from None
    sock.set_inheritable(True)
    return sock


def check_tls(cert: Path | None, key: Path | None) -> None:
    """Refuse a TLS certificate and key that cannot be loaded (one line naming the file)."""
    if cert is None:
        if key is not None:
            raise KnitcapError("--tls-key needs --tls-cert (the certificate chain, PEM)")
        return
    for flag, path in (("--tls-cert", cert), ("--tls-key", key)):
        if path is not None and not path.is_file():
            raise KnitcapError(f"{flag} {path}: no such file")
    context = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
    try:
        context.load_cert_chain(str(cert), None if key is None else str(key))
    except (ssl.SSLError, OSError) as exc:
        raise KnitcapError(
            f"--tls-cert {cert}{'' if key is None else f' / --tls-key {key}'}: cannot be loaded as a "
            f"PEM certificate and its private key ({exc})"
        ) from None


def write_private(text: str, path: Path) -> None:
    """Write ``text`` to ``path`` readable and writable by its owner only (0600), atomically."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def serve(
    app: Any,
    sock: socket.socket,
    *,
    tls_cert: Path | None = None,
    tls_key: Path | None = None,
    access_log: bool = False,
) -> None:
    """Serve ``app`` on the bound ``sock`` with uvicorn (HTTPS with a certificate) until a signal."""
    import copy

    import uvicorn
    from uvicorn.config import LOGGING_CONFIG

    log_config = copy.deepcopy(LOGGING_CONFIG)
    log_config["handlers"]["access"]["stream"] = "ext://sys.stderr"  # stdout is for data
    config = uvicorn.Config(
        app,
        log_config=log_config,
        log_level="info" if access_log else "warning",
        access_log=access_log,
        ssl_certfile=None if tls_cert is None else str(tls_cert),
        ssl_keyfile=None if tls_key is None else str(tls_key),
        server_header=False,
        timeout_graceful_shutdown=5,
    )
    redact = RedactToken()
    for name in ("uvicorn.access", "uvicorn.error", "uvicorn"):
        logging.getLogger(name).addFilter(redact)
    logging.getLogger("uvicorn.error").setLevel(logging.WARNING)
    # uvicorn shuts down gracefully on SIGINT/SIGTERM, then raises the signal again under the
    # handlers it found: these end the serving here, so that the caller still stops the robot and
    # closes the store (under Python's defaults SIGTERM would kill the process first)
    previous = {}
    if threading.current_thread() is threading.main_thread():
        previous = {sig: signal.signal(sig, _stopped) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        uvicorn.Server(config).run(sockets=[sock])
    except _Stopped:
        pass
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


class _Stopped(Exception):
    """A signal ended the serving (:func:`serve`)."""


def _stopped(sig: int, frame: Any) -> None:
    raise _Stopped(sig)
