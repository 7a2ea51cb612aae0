"""The console's web server: a JSON HTTP API over :class:`~knitcap.console.core.Console`, and the page.

``create_app(console, token=None)`` builds the FastAPI application; its OpenAPI schema is at
``/openapi.json`` and documents every status code and media type the server answers with. Every
POST answers with the console state (``GET /api/state``), so a client (the page, a script, a foot
pedal) needs nothing else. (No ``/docs``: Swagger UI would load its assets from a CDN.)

Paths (``{rid}``: a rollout id; ``{eid}``/``{n}``: an evaluation and its trial):

=====================================================  =============================================
``GET  /api/state``                                     everything the page shows
``GET  /api/session-params``                            the set-up form: every parameter, every learner
``GET  /api/sessions``, ``POST /api/sessions``          list; start a session (any learner, any parameter)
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

Status codes: 200; 400 bad input the schema cannot state; 401 no valid token; 403 refused (a Host
that is not loopback, an Origin that is not the console's, a write without
``X-Knitcap-Request: 1``); 404 unknown (or an id out of range); 405 a method the path does not
take (with ``Allow``); 409 a conflict with the state (another rollout moves, a different label, a
STOP of a rollout that does not move, a damaged store); 413 a body over 1 MiB; 422 a malformed
body (NaN, Infinity, unknown keys, out of bounds). Security: :mod:`knitcap.console.security`.
No request names a file: the store and ``out/session-<id>/`` are the only places written.
"""

from __future__ import annotations

import csv
import io
from importlib import resources
from typing import Annotated, Any

from fastapi import Depends, FastAPI, Path, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import HTMLResponse, JSONResponse, PlainTextResponse, Response
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import Route

from knitcap.console import figures, schema
from knitcap.console.bounds import ID_MAX, check_id
from knitcap.console.core import Console
from knitcap.console.errors import ConsoleConflict, NotFound
from knitcap.console.evaluation import TRIALS_MAX
from knitcap.console.schema import EvaluationRequest, LabelRequest, Problem, SessionCreate
from knitcap.console.security import WRITE_HEADER_PARAMETER, Guard, require_write
from knitcap.errors import KnitcapError, StoreError

STATIC_FILES = {
    "htmx.min.js": "text/javascript",
    "console.js": "text/javascript",
    "console.css": "text/css",
}
STATUS_TEXT = {
    303: "the token in the address was traded for a cookie: the same address without it",
    400: "bad input that the schema cannot state (a head that is no rotation, lambda_pre < lambda, ...)",
    401: "no valid token (the console was started with one)",
    403: "refused: a Host that is not loopback, an Origin that is not the console's, or a write "
    "without X-Knitcap-Request: 1",
    404: "no such session, rollout, evaluation, trial or figure (or an id out of range)",
    409: "a conflict with the state: another rollout moves, a different label, a STOP of a "
    "rollout that does not move, a damaged store",
    413: "the body is over 1 MiB",
    422: "a malformed body: not JSON, NaN or Infinity, unknown keys, values out of their bounds",
}
PAGE_CSP = (
    "default-src 'self'; script-src 'self' 'unsafe-eval'; style-src 'self' 'unsafe-inline'; "
    "img-src 'self' data:; connect-src 'self'; frame-ancestors 'none'; form-action 'self'; base-uri 'none'"
)
"""The page loads nothing from elsewhere and posts nowhere else (htmx evaluates its trigger filters)."""
ID = {"minimum": 0, "maximum": ID_MAX, "examples": [1]}


class CSVResponse(Response):
    media_type = "text/csv"


class SVGResponse(Response):
    media_type = "image/svg+xml"


def _static(name: str) -> bytes:
    return resources.files("knitcap.console").joinpath("static", name).read_bytes()


PROBLEM_JSON = {"application/json": {"schema": {"$ref": "#/components/schemas/Problem"}}}


def _responses(*codes: int, json_route: bool = True) -> dict[int | str, dict[str, Any]]:
    """The error answers of a route: JSON ``{"detail": ...}`` (on a route whose answer is CSV or
    SVG too: FastAPI would file them under the route's own media type)."""
    if json_route:
        return {c: {"model": Problem, "description": STATUS_TEXT[c]} for c in codes}
    return {c: {"description": STATUS_TEXT[c], "content": PROBLEM_JSON} for c in codes}


SessionId = Annotated[int, Path(description="a session id", json_schema_extra=ID)]
RolloutId = Annotated[int, Path(description="a rollout id", json_schema_extra=ID)]
EvaluationId = Annotated[
    int, Path(description="an evaluation of the open session (1, 2, ...)", json_schema_extra=ID)
]
TrialNumber = Annotated[
    int,
    Path(
        description="a trial of the evaluation (1, 2, ...)",
        json_schema_extra={"minimum": 1, "maximum": TRIALS_MAX},
    ),
]
FigureName = Annotated[str, Path(description="the figure", json_schema_extra={"enum": list(figures.FIGURES)})]


def create_app(console: Console, *, token: str | None = None) -> FastAPI:
    """The FastAPI application of ``console`` (module docstring); ``token`` None: no token (loopback)."""
    guard_codes = (303, 401, 403) if token is not None else (403,)
    app = FastAPI(
        title="knitcap operator's console",
        version="2",
        docs_url=None,  # Swagger UI would load its assets from a CDN; the schema is /openapi.json
        redoc_url=None,
        description="Run and label rollouts on the robot (paper §VII-C): sessions, rollouts, STOP, labels, "
        "the generation's queue, live figures, evaluation and export. Writes other than STOP need the "
        "header X-Knitcap-Request: 1 and no foreign Origin.",
        responses=_responses(*guard_codes),
    )
    app.state.console = console
    app.add_middleware(Guard, token=token)
    figure_cache: dict[tuple[str, Any, int], bytes] = {}

    def write(path: str, *codes: int, summary: str, **kw: Any) -> Any:
        """A state-changing route: Origin and X-Knitcap-Request checked, documented."""
        return app.post(
            path,
            summary=summary,
            responses=_responses(*codes, 413, 422),
            dependencies=[Depends(require_write)],
            openapi_extra={"parameters": [WRITE_HEADER_PARAMETER]},
            **kw,
        )

    def stop_route(path: str, *codes: int, summary: str) -> Any:
        """A STOP route: open to any client that passes the Guard."""
        return app.post(path, summary=summary, responses=_responses(*codes, 413, 422), tags=["stop"])

    @app.exception_handler(KnitcapError)
    async def knitcap_error(request: Request, exc: KnitcapError) -> JSONResponse:
        if isinstance(exc, NotFound):
            status = 404
        elif isinstance(exc, ConsoleConflict | StoreError):
            status = 409
        else:
            status = 400
        return JSONResponse({"detail": str(exc)}, status)

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException) -> Response:
        headers = dict(exc.headers or {})
        if exc.status_code == 405:  # every method of the path, not only those of one route
            methods: set[str] = set()
            for route in app.routes:
                if isinstance(route, Route) and route.methods and route.path_regex.match(request.url.path):
                    methods |= set(route.methods)
            if methods:
                headers["Allow"] = ", ".join(sorted(methods))
        return JSONResponse({"detail": exc.detail}, exc.status_code, headers=headers)

    @app.exception_handler(RequestValidationError)
    async def invalid(request: Request, exc: RequestValidationError) -> JSONResponse:
        errors = []
        for e in exc.errors():
            e = {k: v for k, v in e.items() if k in ("type", "loc", "msg")}
            errors.append(e)
        return JSONResponse({"detail": errors}, 422)

    # -- the page ---------------------------------------------------------------------------------
    @app.get("/", response_class=HTMLResponse, include_in_schema=False)
    def page() -> Response:
        return HTMLResponse(_static("index.html"), headers={"Content-Security-Policy": PAGE_CSP})

    @app.get("/favicon.ico", include_in_schema=False)
    def favicon() -> Response:
        return Response(status_code=204)

    @app.get("/static/{name}", include_in_schema=False)
    def static(name: str) -> Response:
        if name not in STATIC_FILES:
            return PlainTextResponse("not found", 404)
        return Response(_static(name), media_type=STATIC_FILES[name], headers={"Cache-Control": "no-cache"})

    # -- state and sessions -----------------------------------------------------------------------
    @app.get(
        "/api/state", summary="The console's state: everything the page shows", responses=_responses(409)
    )
    def state() -> dict[str, Any]:
        return console.state()

    @app.get("/api/session-params", summary="Every session parameter and learner (the set-up form)")
    def session_params() -> dict[str, Any]:
        return {"params": schema.params_view(), "surrogates": schema.surrogates_view()}

    @app.get("/api/sessions", summary="The store's robot sessions", responses=_responses(409))
    def sessions() -> list[dict[str, Any]]:
        return console.sessions()

    @write("/api/sessions", 400, 409, summary="Start a new learning session (any learner, any parameter)")
    def create_session(body: SessionCreate) -> dict[str, Any]:
        return console.create_session(body.params())

    @app.get(
        "/api/sessions/{sid}", summary="One session and its rollouts", responses=_responses(404, 409, 422)
    )
    def session(sid: SessionId) -> dict[str, Any]:
        return console.session_detail(sid)

    @write("/api/sessions/{sid}/open", 404, 409, summary="Resume a stored session")
    def open_session(sid: SessionId) -> dict[str, Any]:
        return console.open_session(sid)

    @write("/api/sessions/{sid}/export", 404, 409, summary="Write the session's files into the output folder")
    def export(sid: SessionId) -> dict[str, Any]:
        sid = check_id("session", sid)
        if not any(s["id"] == sid for s in console.sessions()):
            raise NotFound(f"no robot session {sid}")
        if console.session is None or console.session.id != sid:
            raise ConsoleConflict(f"open session {sid} first")
        return {**console.export(), "state": console.state()}

    @app.get(
        "/api/sessions/{sid}/rollouts.csv",
        summary="The session's rollouts as CSV",
        response_class=CSVResponse,
        responses=_responses(*guard_codes, 404, 409, 422, json_route=False),
    )
    def rollouts_csv(sid: SessionId) -> Response:
        rows = console.session_detail(sid)["rollout_rows"]
        buf = io.StringIO()
        if rows:
            writer = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
            writer.writeheader()
            writer.writerows(rows)
        return CSVResponse(
            buf.getvalue(),
            headers={"Content-Disposition": f'attachment; filename="session-{int(sid)}-rollouts.csv"'},
        )

    @app.get("/api/queue", summary="The current generation's rollouts", responses=_responses(409))
    def queue() -> list[dict[str, Any]]:
        return console.queue()

    # -- rollouts ---------------------------------------------------------------------------------
    @stop_route("/api/stop", 409, summary="STOP whatever moves (a foot pedal, the space bar, any client)")
    def stop_any() -> dict[str, Any]:
        return console.stop()

    @write("/api/rollouts/{rid}/run", 404, 409, summary="Move to the start pose and execute the rollout")
    def run(rid: RolloutId) -> dict[str, Any]:
        return console.run(console.rollout_key(rid))

    @stop_route(
        "/api/rollouts/{rid}/stop",
        404,
        409,
        summary="STOP the moving rollout: theta at the press becomes theta_fail",
    )
    def stop(rid: RolloutId) -> dict[str, Any]:
        return console.stop(console.rollout_key(rid))

    @write("/api/rollouts/{rid}/label", 400, 404, 409, summary="Label the executed rollout")
    def label(rid: RolloutId, body: LabelRequest) -> dict[str, Any]:
        return console.label(console.rollout_key(rid), body.label)

    @write("/api/rollouts/{rid}/retry", 404, 409, summary="Discard the unlabelled execution; run it again")
    def retry(rid: RolloutId) -> dict[str, Any]:
        return console.retry(console.rollout_key(rid))

    # -- evaluation -------------------------------------------------------------------------------
    @write("/api/evaluations", 409, summary="Evaluation mode: run the optimized policy 10 times and tally")
    def start_evaluation(body: EvaluationRequest) -> dict[str, Any]:
        return console.start_evaluation(body.trials, body.policy)

    @app.get("/api/evaluations/{eid}", summary="An evaluation's tally", responses=_responses(404, 409, 422))
    def evaluation(eid: EvaluationId) -> dict[str, Any]:
        summary = console.evaluation_summary(check_id("evaluation", eid))
        if summary is None:
            raise NotFound(f"no evaluation {eid}")
        return summary

    @write("/api/evaluations/{eid}/close", 404, 409, summary="Leave evaluation mode")
    def close_evaluation(eid: EvaluationId) -> dict[str, Any]:
        return console.close_evaluation(eid)

    @write("/api/evaluations/{eid}/trials/{n}/run", 404, 409, summary="Execute a trial of the evaluation")
    def trial_run(eid: EvaluationId, n: TrialNumber) -> dict[str, Any]:
        return console.run(console.trial_key(eid, n))

    @stop_route("/api/evaluations/{eid}/trials/{n}/stop", 404, 409, summary="STOP the moving trial")
    def trial_stop(eid: EvaluationId, n: TrialNumber) -> dict[str, Any]:
        return console.stop(console.trial_key(eid, n))

    @write("/api/evaluations/{eid}/trials/{n}/label", 400, 404, 409, summary="Label the trial")
    def trial_label(eid: EvaluationId, n: TrialNumber, body: LabelRequest) -> dict[str, Any]:
        return console.label(console.trial_key(eid, n), body.label)

    @write("/api/evaluations/{eid}/trials/{n}/retry", 404, 409, summary="Run the trial again")
    def trial_retry(eid: EvaluationId, n: TrialNumber) -> dict[str, Any]:
        return console.retry(console.trial_key(eid, n))

    # -- figures ----------------------------------------------------------------------------------
    @app.get(
        "/api/figures/{name}.svg",
        summary="A live figure: reward (Fig. 10), paths, head",
        response_class=SVGResponse,
        responses=_responses(*guard_codes, 404, 409, 422, json_route=False),
    )
    def figure(name: FigureName) -> Response:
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
        return SVGResponse(svg)

    return app
