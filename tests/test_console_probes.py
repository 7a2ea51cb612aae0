"""Hand-made probes of a live console: every bad request a clear 4xx, never a 5xx (issue 12, §VII-C).

A corpus of requests, generated from tables (the session parameters' bounds from
``knitcap.learn.config.session_params()``, every id route, every JSON trick, every origin), is
sent to ``knitcap console`` on 127.0.0.1 (uvicorn in a subprocess; the sim driver on the toy
world) through one keep-alive connection, and each answer's status is checked against the one
expected. Then the console with a token on a non-loopback address (the warning, the token traded
for a cookie, never in the access log), over TLS, and the command's refusals (a busy port, a bad
certificate, damaged stores: one line, exit code 2, the store byte-identical). The table of
probes and status codes is printed and written to ``test-artifacts/console/probes.csv``.
"""

from __future__ import annotations

import collections
import csv
import hashlib
import http.client
import json
import shutil
import socket
import sqlite3
import ssl
import subprocess
import time
from pathlib import Path
from typing import Any

import httpx
import pytest
from console_live import WRITE, LiveConsole, console_cmd, free_port

from knitcap.console.core import Console
from knitcap.learn.config import SURROGATE_SETTINGS, session_params
from knitcap.worlds.robot.sim import SimDriver
from knitcap.worlds.toy import ToyWorld

REPO = Path(__file__).resolve().parents[1]
ARTIFACTS = REPO / "test-artifacts" / "console"
BIG = 2**63
ID_ROUTES = [
    ("GET", "/api/sessions/{x}"),
    ("POST", "/api/sessions/{x}/open"),
    ("POST", "/api/sessions/{x}/export"),
    ("GET", "/api/sessions/{x}/rollouts.csv"),
    ("POST", "/api/rollouts/{x}/run"),
    ("POST", "/api/rollouts/{x}/stop"),
    ("POST", "/api/rollouts/{x}/retry"),
    ("GET", "/api/evaluations/{x}"),
    ("POST", "/api/evaluations/{x}/close"),
    ("POST", "/api/evaluations/{x}/trials/1/run"),
    ("POST", "/api/evaluations/1/trials/{x}/stop"),
    ("POST", "/api/evaluations/{x}/trials/1/retry"),
]
JSON_TRICKS = {
    "NaN": b'{"sigma0": NaN}',
    "Infinity": b'{"sigma0": Infinity}',
    "-Infinity": b'{"c_contact": -Infinity}',
    "1e400": b'{"sigma0": 1e400}',
    "long int": b'{"seed": ' + b"9" * 5000 + b"}",
    "deep": b"[" * 100_000 + b"]" * 100_000,
    "not JSON": b"{'sigma0': 0.3}",
    "truncated": b'{"sigma0": 0.3',
}


class Probes:
    """Sends probes on one keep-alive connection and records (group, probe, expected, status)."""

    def __init__(self, port: int) -> None:
        self.conn = http.client.HTTPConnection("127.0.0.1", port, timeout=60)
        self.rows: list[tuple[str, str, int, int]] = []
        self.sock: Any = None
        self.reused = 0

    def send(
        self,
        group: str,
        method: str,
        path: str,
        expected: int,
        body: bytes | None = None,
        headers: dict[str, str] | None = None,
        *,
        write: bool = True,
    ) -> dict[str, Any] | list[Any] | None:
        hs = {**(WRITE if write else {}), **(headers or {})}
        if body is not None:
            hs.setdefault("Content-Type", "application/json")
        self.conn.request(method, path, body=body, headers=hs)
        r = self.conn.getresponse()
        data = r.read()
        if self.sock is not None and self.conn.sock is self.sock:
            self.reused += 1
        self.sock = self.conn.sock
        self.rows.append((group, f"{method} {path[:70]}", expected, r.status))
        assert r.status == expected, (group, method, path[:200], r.status, data[:300])
        assert r.getheader("connection", "").lower() != "close" or r.status == 413, (method, path)
        ctype = r.getheader("content-type", "")
        if "json" in ctype:
            out = json.loads(data)
            if r.status >= 400:
                assert isinstance(out, dict) and out.get("detail"), data[:200]
            return out
        return None

    def json(self, group: str, method: str, path: str, expected: int, obj: Any, **kw: Any) -> Any:
        return self.send(group, method, path, expected, json.dumps(obj).encode(), **kw)


def out_of_bounds(p: Any) -> list[Any]:
    """Values of a session parameter that its Param refuses: beyond each bound, wrong types."""
    bad: list[Any] = ["1", True, [1], {"v": 1}]
    if p.choices is not None:
        return [*bad, "no-such-choice", 1]
    if p.seed:
        return [*bad, -1, 2**32, 1.5]
    if p.low is not None:
        bad.append(p.low if p.low_open else (p.low - 1 if p.kind is int else p.low - 1e-9))
    if p.high is not None:
        bad.append(p.high if p.high_open else (p.high + 1 if p.kind is int else p.high + 1e-9))
    if p.kind is int:
        bad.append(2.5)
    return bad


def test_the_console_answers_every_probe_as_documented(tmp_path: Path) -> None:
    con = LiveConsole(tmp_path / "s.sqlite", speed=1.0, duration=20.0)
    try:
        p = Probes(con.port)
        st = p.json("setup", "POST", "/api/sessions", 200, {"seed": 5, "popsize": 4})
        sid, rid = st["session"]["id"], st["next"]["rollout_id"]
        other_rid = st["queue"][1]["rollout_id"]

        # every learner can be started, with its parameters (knitcap.learn.config)
        for name, settings in SURROGATE_SETTINGS.items():
            st = p.json("learners", "POST", "/api/sessions", 200, {"surrogate": name, "seed": 1})
            assert st["session"]["surrogate"] == name
            flat = settings().to_flat()
            st = p.json("learners", "POST", "/api/sessions", 200, {"surrogate": name, "seed": 1, **flat})
            assert st["session"]["surrogate_params"] == flat
        st = p.json(
            "learners",
            "POST",
            "/api/sessions",
            200,
            {"surrogate": "failure-structure", "failure_pool": 120, "failure_attribution": "window"},
        )
        assert st["session"]["surrogate_params"]["failure_pool"] == 120
        assert st["session"]["config"]["stop_rule"] == "majority"
        p.send("learners", "POST", f"/api/sessions/{sid}/open", 200)

        # every session parameter out of its bounds: 422, each bound from its Param
        for prm in session_params():
            if prm.name in ("stop_rule", "surrogate"):
                continue
            learner = next(
                iter(s for s in SURROGATE_SETTINGS if prm.name in SURROGATE_SETTINGS[s].field_of()), None
            )
            base = {} if learner is None else {"surrogate": learner}
            for value in out_of_bounds(prm):
                p.json("bounds", "POST", "/api/sessions", 422, {**base, prm.name: value})
        for body in (
            {"stop_rule": "budget"},
            {"bogus": 1},
            {"surrogate": "none", "k": 2},
            {"surrogate": "lq", "failure_pool": 300},
            {"surrogate": "no-such-learner"},
            {"surrogate": None},
            [],
            "text",
            {"head": "head.json"},
        ):
            p.json("bounds", "POST", "/api/sessions", 422, body)
        for body in (
            {"trials": 0},
            {"trials": 101},
            {"trials": 2.5},
            {"trials": True},
            {"policy": "worst"},
            {"x": 1},
        ):
            p.json("bounds", "POST", "/api/evaluations", 422, body)
        for body in ({"label": "meh"}, {}, {"label": "failed", "theta": 1.0}, {"label": None}):
            p.json("bounds", "POST", f"/api/rollouts/{rid}/label", 422, body)

        # rules JSON Schema cannot state: 400 with the rule
        head = json.loads(json.dumps(con.state()["session"]["head"]))
        for body in (
            {"lambda_pre": 2},
            {"surrogate": "failure-structure", "failure_pool": 2},
            {"x0_low": 1.5, "x0_high": 1.0},
            {"head": {**head, "rotation": [[1, 0, 0], [0, 1, 0], [0, 0, -1]]}},
            {"head": {**head, "rotation": [[0.5, 0, 0], [0, 1, 0], [0, 0, 1]]}},
        ):
            p.json("cross-field", "POST", "/api/sessions", 400, body)

        # heads: unknown keys and malformed fields are refused (422), a head file's own keys accepted
        for extra in ({"nose": [0, 0, 0]}, {"Semi_axes": [0.1, 0.1, 0.1]}, {"unit": "mm"}):
            p.json("head", "POST", "/api/sessions", 422, {"head": {**head, **extra}})
        for change in (
            {"semi_axes": [0.08, 0.1]},
            {"semi_axes": [0.08, 0.1, -0.11]},
            {"center": [0, 0, "x"]},
            {"rotation": [[2, 0, 0], [0, 1, 0], [0, 0, 1]]},
            {"units": "inch"},
            {"schema": "knitcap.head/2"},
        ):
            p.json("head", "POST", "/api/sessions", 422, {"head": {**head, **change}})
        st = p.json(
            "head", "POST", "/api/sessions", 200, {"head": {**head, "rmsd_upper_head": 0.002, "fit": {}}}
        )
        p.send("head", "POST", f"/api/sessions/{sid}/open", 200)

        # JSON that is not JSON numbers: 422 before anything reads it
        for name, body in JSON_TRICKS.items():
            for path in ("/api/sessions", "/api/evaluations", f"/api/rollouts/{rid}/label"):
                p.send(f"json {name}", "POST", path, 422, body)

        # ids out of range name nothing: 404; ids that are not integers: 422
        for method, route in ID_ROUTES:
            for x in (BIG, 2**64, 10**30, -1, 999_999):
                p.send("ids", method, route.format(x=x), 404)
            for x in ("abc", "1.5", "1e3"):
                p.send("ids", method, route.format(x=x), 422)
        p.send("ids", "GET", "/api/figures/nope.svg", 404)

        # methods a path does not take: 405 with every method it does take in Allow
        for method, path in (
            ("OPTIONS", "/api/sessions"),
            ("DELETE", "/api/state"),
            ("PUT", f"/api/rollouts/{rid}/run"),
        ):
            p.send("methods", method, path, 405)

        # origins and the write header
        p.json("origin", "POST", "/api/sessions", 403, {}, write=False)
        p.json("origin", "POST", "/api/sessions", 403, {}, headers={"X-Knitcap-Request": "yes"})
        for origin in (
            "null",
            "http://evil.example",
            f"http://127.0.0.1:{con.port + 1}",
            f"https://127.0.0.1:{con.port}",
        ):
            p.json("origin", "POST", "/api/sessions", 403, {}, headers={"Origin": origin})
            p.send("origin", "POST", f"/api/rollouts/{rid}/run", 403, headers={"Origin": origin})
            p.send("origin", "POST", "/api/stop", 200, headers={"Origin": origin}, write=False)
        p.send("origin", "GET", "/api/state", 403, headers={"Host": "evil.example"})
        p.send(
            "origin",
            "POST",
            f"/api/sessions/{sid}/open",
            200,
            headers={"Origin": f"http://127.0.0.1:{con.port}"},
        )

        # STOP of a rollout that is not moving: 409, and nothing stops
        events = len(con.events())
        p.send("stop", "POST", f"/api/rollouts/{rid}/stop", 409, write=False)
        assert len(con.events()) == events
        p.send("stop", "POST", f"/api/rollouts/{rid}/run", 200)
        con.wait_phase("running")
        p.send("stop", "POST", f"/api/rollouts/{other_rid}/stop", 409, write=False)  # not the moving one
        p.send("stop", "POST", "/api/evaluations/1/trials/1/stop", 404, write=False)
        time.sleep(0.3)
        st = con.state()
        assert st["phase"] == "running" and st["job"]["rollout_id"] == rid  # it kept moving
        assert [k for _, k, _ in con.events()].count("stop") == 0
        p.send("stop", "POST", f"/api/rollouts/{rid}/stop", 200, write=False)
        st = con.wait_phase("label")
        assert st["job"]["execution"]["stopped"] and st["job"]["rollout_id"] == rid
        p.send("stop", "POST", f"/api/rollouts/{rid}/stop", 200, write=False)  # the same press again
        p.json("stop", "POST", f"/api/rollouts/{rid}/label", 400, {"label": "perfect"})  # it slipped
        p.json("stop", "POST", f"/api/rollouts/{rid}/label", 200, {"label": "failed"})
        p.send("stop", "POST", f"/api/rollouts/{rid}/stop", 409, write=False)  # labelled
        p.json("stop", "POST", f"/api/rollouts/{rid}/label", 409, {"label": "successful"})

        # bodies over 1 MiB: 413 (with a length, and chunked without one)
        big = b'{"pad": "' + b"x" * (3 << 19) + b'"}'
        p.send("size", "POST", "/api/sessions", 413, big)
        p.conn.close()
        p.conn = http.client.HTTPConnection("127.0.0.1", con.port, timeout=60)
        p.sock = None
        r = httpx.post(
            f"{con.url}/api/sessions",
            content=iter([big[i : i + 65536] for i in range(0, len(big), 65536)]),
            headers={**WRITE, "Content-Type": "application/json"},
        )
        assert r.status_code == 413
        p.rows.append(("size", "POST /api/sessions (chunked)", 413, r.status_code))
        p.send("size", "GET", "/api/state", 200)

        statuses = collections.Counter(s for *_, s in p.rows)
        assert p.reused >= len(p.rows) - 5  # errors never reset the keep-alive connection
        assert not [s for s in con.status_counts() if s >= 500]
        assert "Traceback" not in con.log.read_text()
        report(p.rows, "live console (loopback, no token)")
        print(f"status codes: {dict(sorted(statuses.items()))}")
    finally:
        con.close()


def report(rows: list[tuple[str, str, int, int]], title: str) -> None:
    """Print the probes by group and status, and add them to test-artifacts/console/probes.csv."""
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    path = ARTIFACTS / "probes.csv"
    new = not path.exists() or path.stat().st_mtime < time.time() - 600
    with path.open("w" if new else "a", newline="") as fh:
        w = csv.writer(fh)
        if new:
            w.writerow(["console", "group", "probe", "expected", "status"])
        for group, probe, expected, status in rows:
            w.writerow([title, group, probe, expected, status])
    by_group: dict[str, collections.Counter[int]] = collections.defaultdict(collections.Counter)
    for group, _, _, status in rows:
        by_group[group][status] += 1
    print(f"\n{title}: {len(rows)} probes")
    for group, counts in by_group.items():
        print(f"  {group:22s} {sum(counts.values()):4d}  {dict(sorted(counts.items()))}")


def self_signed(folder: Path) -> tuple[Path, Path]:
    """A self-signed certificate for 127.0.0.1 and its key (openssl, else the cryptography package)."""
    cert, key = folder / "cert.pem", folder / "key.pem"
    if shutil.which("openssl") is not None:
        args = ["req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "1", "-subj", "/CN=127.0.0.1"]
        args += ["-addext", "subjectAltName=IP:127.0.0.1", "-keyout", str(key), "-out", str(cert)]
        subprocess.run(["openssl", *args], check=True, capture_output=True)
        return cert, key
    import datetime
    import ipaddress

    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import NameOID

    k = ec.generate_private_key(ec.SECP256R1())
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "127.0.0.1")])
    now = datetime.datetime.now(datetime.UTC)
    crt = (
        x509.CertificateBuilder()
        .subject_name(name)
        .issuer_name(name)
        .public_key(k.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(now + datetime.timedelta(days=1))
        .add_extension(
            x509.SubjectAlternativeName([x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]), False
        )
        .add_extension(x509.BasicConstraints(ca=True, path_length=None), True)
        .sign(k, hashes.SHA256())
    )
    pem = serialization.Encoding.PEM
    cert.write_bytes(crt.public_bytes(pem))
    key.write_bytes(k.private_bytes(pem, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()))
    return cert, key


def test_token_tls_and_refusals_of_the_command(tmp_path: Path) -> None:
    token = "probe-token-0123456789"
    rows: list[tuple[str, str, int, int]] = []
    cert, key = self_signed(tmp_path)
    # refusals, all at once: one line on stderr, exit code 2, the store untouched
    good = tmp_path / "good.sqlite"
    made = Console(good, SimDriver(ToyWorld.from_params(), prepare_time=0.0), duration=1.0, samples=20)
    made.create_session({"seed": 2, "popsize": 4})
    made.close()
    busy = socket.create_server(("127.0.0.1", 0))  # another program holds the port
    try:
        busy_port = busy.getsockname()[1]
        damaged = {}
        for name, sql in (
            ("config", "UPDATE sessions SET config = '{bad'"),
            ("world_params", "UPDATE sessions SET world_params = 'null'"),
            ("controls", "UPDATE rollouts SET controls = '[1,' WHERE id = 1"),
        ):
            damaged[name] = tmp_path / f"damaged-{name}.sqlite"
            shutil.copy(good, damaged[name])
            c = sqlite3.connect(damaged[name])
            c.execute(sql)
            c.commit()
            c.execute("PRAGMA wal_checkpoint(TRUNCATE)")
            c.close()
        garbage = tmp_path / "garbage.pem"
        garbage.write_text("not a certificate\n")
        cases = {
            "port in use": console_cmd(tmp_path / "other.sqlite", busy_port),
            "--tls-key alone": console_cmd(tmp_path / "other.sqlite", free_port(), "--tls-key", str(key)),
            "a bad certificate": console_cmd(
                tmp_path / "other.sqlite", free_port(), "--tls-cert", str(garbage)
            ),
            "no such certificate": console_cmd(
                tmp_path / "other.sqlite", free_port(), "--tls-cert", "nope.pem"
            ),
            "--port 0": console_cmd(tmp_path / "other.sqlite", 0),
            "a token that is no cookie": [
                *console_cmd(tmp_path / "other.sqlite", free_port()),
                "--token",
                "a b;c=d",
            ],
            "--duration nan": [
                *console_cmd(tmp_path / "other.sqlite", free_port())[:-4],
                "--duration",
                "nan",
            ],
            **{f"damaged {n}": console_cmd(db, free_port()) for n, db in damaged.items()},
        }
        digests = {n: hashlib.sha256(db.read_bytes()).hexdigest() for n, db in damaged.items()}
        procs = {
            n: subprocess.Popen(c, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            for n, c in cases.items()
        }
        errs = {}
        for name, proc in procs.items():
            _, err = proc.communicate(timeout=90)
            errs[name] = err
            lines = err.strip().splitlines()
            assert proc.returncode == 2 and len(lines) == 1 and lines[0].startswith("knitcap: error: "), (
                name,
                err,
            )
            assert "Traceback" not in err and "uvicorn" not in err.lower() and "ERROR:" not in err, (
                name,
                err,
            )
            rows.append(("command refusals", name, 2, proc.returncode))
        assert "is in use" in errs["port in use"] and "damaged" in errs["damaged config"]
        for n, db in damaged.items():
            assert hashlib.sha256(db.read_bytes()).hexdigest() == digests[n], n  # byte-identical
            c = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
            assert not c.execute("SELECT 1 FROM sqlite_master WHERE name = 'console_events'").fetchall()
            c.close()
        assert not (tmp_path / "other.sqlite").exists()  # a refused start opens no store
    finally:
        busy.close()

    # a token on a non-loopback address, without TLS: the warning; the token only once in an address
    con = LiveConsole(tmp_path / "t.sqlite", "--host", "0.0.0.0", "--token", token, speed=50.0, duration=1.0)
    try:
        log = con.log.read_text()
        warnings = [line for line in log.splitlines() if "warning" in line]
        assert len(warnings) == 1 and "TLS" in warnings[0]
        assert token not in log  # not printed: it is in a file only its owner can read
        url_file = tmp_path / "t-console" / "console-url.txt"
        assert url_file.read_text().strip().endswith(f"?token={token}")
        assert url_file.stat().st_mode & 0o077 == 0
        c = httpx.Client(base_url=con.url, headers=WRITE, follow_redirects=False)
        probes = [
            ("GET", "/api/state", {}, 401),
            ("GET", "/", {}, 401),
            ("GET", "/static/console.js", {}, 401),
            ("GET", "/api/state", {"Authorization": "Bearer wrong-token-xxxx"}, 401),
            ("GET", "/api/state", {"Cookie": "knitcap_token=wrong"}, 401),
            ("POST", "/api/stop", {}, 401),
            ("POST", f"/api/stop?token={token}", {}, 401),  # a token in the address never authorises a write
            ("GET", "/api/state?token=wrong", {}, 401),
            ("GET", "/api/state", {"Authorization": f"Bearer {token}"}, 200),
            ("POST", "/api/sessions", {"Authorization": f"Bearer {token}", "Origin": "null"}, 403),
        ]
        for method, path, headers, expected in probes:
            r = c.request(method, path, headers=headers, json={} if method == "POST" else None)
            rows.append(("token", f"{method} {path.replace(token, 'T')}", expected, r.status_code))
            assert r.status_code == expected, (method, path, r.text)
        r = c.get(f"/api/state?token={token}&v=2")
        rows.append(("token", "GET /api/state?token=T&v=2", 303, r.status_code))
        assert r.status_code == 303 and r.headers["location"] == "/api/state?v=2"
        cookie = r.headers["set-cookie"].lower()
        assert "httponly" in cookie and "samesite=strict" in cookie and "secure" not in cookie
        r = c.get("/api/state", headers={"Cookie": f"knitcap_token={token}"})
        rows.append(("token", "GET /api/state (cookie)", 200, r.status_code))
        assert r.status_code == 200
        r = c.get(f"/?token={token}")
        assert r.status_code == 303 and r.headers["location"] == "/"
        c.close()
        time.sleep(0.2)
        log = con.log.read_text()
        assert token not in log and "token=***" in log  # uvicorn's access log masks it
    finally:
        con.close()

    # TLS: uvicorn serves HTTPS with the certificate; the cookie is Secure
    con_tls = LiveConsole(
        tmp_path / "tls.sqlite", "--tls-cert", str(cert), "--tls-key", str(key), "--token", token
    )
    try:
        c = httpx.Client(
            base_url=f"https://127.0.0.1:{con_tls.port}",
            verify=ssl.create_default_context(cafile=str(cert)),
            follow_redirects=False,
        )
        r = c.get("/api/state", headers={"Authorization": f"Bearer {token}"})
        rows.append(("tls", "GET https /api/state", 200, r.status_code))
        assert r.status_code == 200 and r.json()["phase"] == "setup"
        r = c.get(f"/?token={token}")
        rows.append(("tls", "GET https /?token=T", 303, r.status_code))
        assert r.status_code == 303 and "secure" in r.headers["set-cookie"].lower()
        with pytest.raises(httpx.HTTPError):
            httpx.get(f"http://127.0.0.1:{con_tls.port}/api/state", timeout=5)
        assert "warning" not in con_tls.log.read_text()
        c.close()
    finally:
        con_tls.close()
    report(rows, "command, token and TLS")
    assert all(e == s for _, _, e, s in rows)
