"""The console's web server: a JSON HTTP API over :class:`~knitcap.console.core.Console`, and the page.

``create_app(console, token=None)`` builds the FastAPI application; its OpenAPI schema is at
``/openapi.json``. Every POST answers with the console
state (``GET /api/state``), so a client (the page, a script, a foot pedal) needs nothing else. (No ``/docs``:
Swagger UI would load its assets from a CDN.)

Paths (``{rid}``: a rollout id; ``{eid}``/``{n}``: an evaluation and its trial):

=====================================================  =============================================
``GET  /api/state``                                     everything the page shows
``GET  /api/sessions``, ``POST /api/sessions``          list; start a session (N, sigma0, surrogate, head)
``GET  /api/sessions/{sid}``                            one session and its rollouts
``POST /api/sessions/{sid}/open``                       resume a stored session
``POST /api/sessions/{sid}/export``                     write its files into the output folder
``GET  /api/sessions/{sid}/rollouts.csv``               its rollouts as CSV (download)
``GET  /api/queue``                                     the current generation's rollouts
``POST /api/rollouts/{rid}/run``                        move to the start pose and execute
``POST /api/rollouts/{rid}/stop``, ``POST /api/stop``   STOP (theta at the press becomes theta_fail)
``POST /api/rollouts/{rid}/label``                      ``{"label": "failed"|"successful"|"perfect"}``
``POST /api/rollouts/{rid}/retry``                      discard an unlabelled execution, run it again
``POST /api/evaluations``                               run the optimized policy 10 times and tally
``GET  /api/evaluations/{eid}``                         an evaluation's tally
``POST /api/evaluations/{eid}/trials/{n}/run|stop|label|retry``   as for rollouts
``POST /api/evaluations/{eid}/close``                   leave evaluation mode
``GET  /api/figures/{reward|paths|head}.svg``           live figures
=====================================================  =============================================

Security: with a token every request (the page, the API, the figures, the static files) needs it,
as ``Authorization: Bearer T``, the ``knitcap_token`` cookie (set when the page is opened once as
``/?token=T``), or ``?token=T``. Without a token (loopback only) the Host header must be a
loopback name (no DNS rebinding). Cross-site POSTs are refused (the Origin must match the Host).
No request names a file: the store and ``out/session-<id>/`` are the only places written.
"""

from __future__ import annotations

import hmac
from importlib import resources
from typing import Any, Literal

from fastapi import FastAPI, Request
from fastapi.responses import HTMLResponse, JSONResponse, PlainTextResponse, RedirectResponse, Response
from pydantic import BaseModel, Field

from knitcap.console.core import EVALUATION_TRIALS, Console, ConsoleConflict, NotFound
from knitcap.errors import KnitcapError

TOKEN_COOKIE = "knitcap_token"
LOOPBACK_NAMES = ("127.0.0.1", "localhost", "[::1]", "::1")
STATIC_FILES = {
    "htmx.min.js": "text/javascript",
    "console.js": "text/javascript",
    "console.css": "text/css",
}


class SessionCreate(BaseModel):
    """A new learning session (defaults: the paper's choices, §VII-B)."""

    n_controls: int = Field(6, ge=4, le=20, description="N, the number of B-spline control points")
    sigma0: float = Field(0.39269908169872414, gt=0, le=3.2, description="initial CMA-ES step size (rad)")
    surrogate: str = Field("preselect", description="none | preselect | replace | lq")
    popsize: int | None = Field(None, ge=2, le=100, description="lambda (default 4 + 3 ln N)")
    seed: int | None = Field(None, ge=0, description="session seed (random if not given)")
    max_rollouts: int = Field(300, ge=1, le=10000, description="budget of real rollouts")
    c_contact: float = Field(0.1, ge=0, le=1, description="c_contact of eq. (6)")
    k: int = Field(2, ge=1, le=50, description="neighbours of the kNN surrogate")
    lambda_pre: int = Field(60, ge=2, le=10000, description="candidates drawn for preselection")
    head: dict[str, Any] | None = Field(
        None, description="a knitcap.head/1 document (default: the console's)"
    )


class LabelRequest(BaseModel):
    """The operator's verdict on an executed rollout (§VII-C)."""

    label: Literal["failed", "successful", "perfect"]


class EvaluationRequest(BaseModel):
    """Run a policy ``trials`` times: the optimizer's mean ("mean", the optimized policy) or the
    best labelled rollout's policy ("best")."""

    trials: int = Field(EVALUATION_TRIALS, ge=1, le=100)
    policy: Literal["mean", "best"] = "mean"


def _static(name: str) -> bytes:
    return resources.files("knitcap.console").joinpath("static", name).read_bytes()


def _host_only(host: str) -> str:
    host = host.strip().lower()
    if host.startswith("["):
        return host[: host.find("]") + 1]
    return host.rsplit(":", 1)[0] if host.count(":") == 1 else host


def create_app(console: Console, *, token: str | None = None) -> FastAPI:
    """The FastAPI application of ``console`` (module docstring); ``token`` None: no token (loopback)."""
    app = FastAPI(
        title="knitcap operator's console",
        version="1",
        docs_url=None,  # Swagger UI would load its assets from a CDN; the schema is /openapi.json
        redoc_url=None,
        description="Run and label rollouts on the robot (paper §VII-C): sessions, rollouts, STOP, labels, "
        "the generation's queue, live figures, evaluation and export.",
    )
    app.state.console = console
    figure_cache: dict[tuple[str, Any, int], bytes] = {}

    @app.middleware("http")
    async def guard(request: Request, call_next: Any) -> Response:
        host = request.headers.get("host", "")
        if token is not None:
            given = request.headers.get("authorization", "")
            given = given[7:] if given.lower().startswith("bearer ") else ""
            given = given or request.cookies.get(TOKEN_COOKIE, "") or request.query_params.get("token", "")
            if not hmac.compare_digest(given.encode(), token.encode()):
                return JSONResponse({"detail": "a valid token is needed (open the page as /?token=...)"}, 401)
        elif _host_only(host) not in LOOPBACK_NAMES:
            return JSONResponse(
                {"detail": f"host {host!r} refused: this console listens on loopback only"}, 403
            )
        origin = request.headers.get("origin")
        if request.method not in ("GET", "HEAD", "OPTIONS") and origin is not None and origin != "null":
            if origin.split("://", 1)[-1].lower() != host.lower():
                return JSONResponse({"detail": f"cross-site request from {origin} refused"}, 403)
        response = await call_next(request)
        response.headers["X-Content-Type-Options"] = "nosniff"
        response.headers["X-Frame-Options"] = "DENY"
        response.headers["Cache-Control"] = response.headers.get("Cache-Control", "no-store")
        return response

    @app.exception_handler(KnitcapError)
    async def knitcap_error(request: Request, exc: KnitcapError) -> JSONResponse:
        status = 409 if isinstance(exc, ConsoleConflict) else 404 if isinstance(exc, NotFound) else 400
        return JSONResponse({"detail": str(exc)}, status)

    # -- the page ---------------------------------------------------------------------------------
    @app.get("/", response_class=HTMLResponse, include_in_schema=False)
    def page(request: Request) -> Response:
        if token is not None and request.query_params.get("token"):
            resp = RedirectResponse("/", status_code=303)
            resp.set_cookie(TOKEN_COOKIE, token, httponly=True, samesite="strict")
            return resp
        return HTMLResponse(_static("index.html"))

    @app.get("/favicon.ico", include_in_schema=False)
    def favicon() -> Response:
        return Response(status_code=204)

    @app.get("/static/{name}", include_in_schema=False)
    def static(name: str) -> Response:
        if name not in STATIC_FILES:
            return PlainTextResponse("not found", 404)
        return Response(_static(name), media_type=STATIC_FILES[name], headers={"Cache-Control": "no-cache"})

    # -- state and sessions -----------------------------------------------------------------------
    @app.get("/api/state", summary="The console's state: everything the page shows")
    def state() -> dict[str, Any]:
        return console.state()

    @app.get("/api/sessions", summary="The store's robot sessions")
    def sessions() -> list[dict[str, Any]]:
        return console.sessions()

    @app.post("/api/sessions", summary="Start a new learning session")
    def create_session(body: SessionCreate) -> dict[str, Any]:
        return console.create_session(body.model_dump())

    @app.get("/api/sessions/{sid}", summary="One session and its rollouts")
    def session(sid: int) -> dict[str, Any]:
        match = [s for s in console.sessions() if s["id"] == sid]
        if not match:
            raise NotFound(f"no robot session {sid}")
        rows = [r.to_row() for r in console.store.rollouts(sid)]
        return {**match[0], "rollout_rows": rows}

    @app.post("/api/sessions/{sid}/open", summary="Resume a stored session")
    def open_session(sid: int) -> dict[str, Any]:
        return console.open_session(sid)

    @app.post("/api/sessions/{sid}/export", summary="Write the session's files into the output folder")
    def export(sid: int) -> dict[str, Any]:
        if console.session is None or console.session.id != sid:
            raise ConsoleConflict(f"open session {sid} first")
        return {**console.export(), "state": console.state()}

    @app.get("/api/sessions/{sid}/rollouts.csv", summary="The session's rollouts as CSV")
    def rollouts_csv(sid: int) -> Response:
        import csv
        import io

        if not any(s["id"] == sid for s in console.sessions()):
            raise NotFound(f"no robot session {sid}")
        rows = [r.to_row() for r in console.store.rollouts(sid)]
        buf = io.StringIO()
        if rows:
            writer = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
            writer.writeheader()
            writer.writerows(rows)
        return Response(
            buf.getvalue(),
            media_type="text/csv",
            headers={"Content-Disposition": f'attachment; filename="session-{sid}-rollouts.csv"'},
        )

    @app.get("/api/queue", summary="The current generation's rollouts")
    def queue() -> list[dict[str, Any]]:
        return console.queue()

    # -- rollouts ---------------------------------------------------------------------------------
    @app.post("/api/stop", summary="STOP whatever moves (for a foot pedal or the space bar)")
    def stop_any() -> dict[str, Any]:
        return console.stop()

    @app.post("/api/rollouts/{rid}/run", summary="Move to the start pose and execute the rollout")
    def run(rid: int) -> dict[str, Any]:
        return console.run(f"rollout:{rid}")

    @app.post("/api/rollouts/{rid}/stop", summary="STOP the rollout: theta at the press becomes theta_fail")
    def stop(rid: int) -> dict[str, Any]:
        return console.stop(f"rollout:{rid}")

    @app.post("/api/rollouts/{rid}/label", summary="Label the executed rollout failed, successful or perfect")
    def label(rid: int, body: LabelRequest) -> dict[str, Any]:
        return console.label(f"rollout:{rid}", body.label)

    @app.post("/api/rollouts/{rid}/retry", summary="Discard the unlabelled execution; run the rollout again")
    def retry(rid: int) -> dict[str, Any]:
        return console.retry(f"rollout:{rid}")

    # -- evaluation -------------------------------------------------------------------------------
    @app.post("/api/evaluations", summary="Evaluation mode: run the optimized policy 10 times and tally")
    def start_evaluation(body: EvaluationRequest) -> dict[str, Any]:
        return console.start_evaluation(body.trials, body.policy)

    @app.get("/api/evaluations/{eid}", summary="An evaluation's tally")
    def evaluation(eid: int) -> dict[str, Any]:
        summary = console.evaluation_summary(eid)
        if summary is None:
            raise NotFound(f"no evaluation {eid}")
        return summary

    @app.post("/api/evaluations/{eid}/close", summary="Leave evaluation mode")
    def close_evaluation(eid: int) -> dict[str, Any]:
        return console.close_evaluation()

    @app.post("/api/evaluations/{eid}/trials/{n}/run", summary="Execute a trial of the evaluation")
    def trial_run(eid: int, n: int) -> dict[str, Any]:
        return console.run(f"trial:{eid}:{n}")

    @app.post("/api/evaluations/{eid}/trials/{n}/stop", summary="STOP the trial")
    def trial_stop(eid: int, n: int) -> dict[str, Any]:
        return console.stop(f"trial:{eid}:{n}")

    @app.post("/api/evaluations/{eid}/trials/{n}/label", summary="Label the trial")
    def trial_label(eid: int, n: int, body: LabelRequest) -> dict[str, Any]:
        return console.label(f"trial:{eid}:{n}", body.label)

    @app.post("/api/evaluations/{eid}/trials/{n}/retry", summary="Run the trial again")
    def trial_retry(eid: int, n: int) -> dict[str, Any]:
        return console.retry(f"trial:{eid}:{n}")

    # -- figures ----------------------------------------------------------------------------------
    @app.get("/api/figures/{name}.svg", summary="A live figure: reward (Fig. 10), paths, head")
    def figure(name: str) -> Response:
        from knitcap.console import figures

        if name not in figures.FIGURES:
            raise NotFound(f"no figure {name!r}; choose one of {', '.join(figures.FIGURES)}")
        data = console.figure_data()
        key = (name, data.get("session"), int(data.get("version", -1)))
        svg = figure_cache.get(key)
        if svg is None:
            svg = figures.render(name, data)
            if len(figure_cache) > 30:
                figure_cache.clear()
            figure_cache[key] = svg
        return Response(svg, media_type="image/svg+xml")

    return app
