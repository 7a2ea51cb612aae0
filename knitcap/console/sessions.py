"""The console's sessions: robot sessions in the store, new ones from the set-up, stored ones resumed.

A robot session is a :class:`~knitcap.learn.session.LearningSession` of the world ``robot``
(:class:`~knitcap.worlds.robot.world.RobotWorld`) whose configuration comes from the set-up form
through :meth:`SessionConfig.from_flat <knitcap.learn.config.SessionConfig.from_flat>` (the one
validation of every session parameter; blank ones take :mod:`knitcap.learn.config`'s defaults; a
blank seed is drawn by :func:`knitcap.seeds.resolve`, printed and stored) with the stop rule
``majority`` (§VII-C: "learning stops when more than half of the rollouts of one generation were
successful or perfect"). Its world parameters hold the head
the trajectories are made for (a ``knitcap.head/1`` document; a resumed session uses it again), and
for the record the trajectory's duration and number of poses (a console always uses its own
``--duration`` and ``--samples``).

Reading the store goes through :func:`read`: a damaged row (JSON that does not parse, a field
that is not what it must be) is one :class:`~knitcap.errors.StoreError` naming the store and what
could not be read, never a traceback; the console then refuses the store without writing to it.
"""

from __future__ import annotations

import sqlite3
from collections.abc import Callable, Mapping
from typing import Any, TypeVar

import numpy as np

from knitcap import seeds
from knitcap.console.errors import ConsoleConflict, NotFound
from knitcap.console.jobs import Job, rollout_key
from knitcap.errors import KnitcapError, StoreError
from knitcap.head.model import HeadModel
from knitcap.learn.config import SessionConfig
from knitcap.learn.session import LearningSession
from knitcap.store import Store
from knitcap.worlds.robot.driver import RobotDriver
from knitcap.worlds.robot.world import ROBOT_WORLD, RobotWorld

STOP_RULE = "majority"
"""The stop rule of every robot session (§VII-C)."""

T = TypeVar("T")


def read(store: Store, what: str, fn: Callable[[], T]) -> T:
    """``fn()``, a read of ``store``; anything but a :class:`KnitcapError` it raises (a damaged
    row) becomes one :class:`StoreError` that names ``what``."""
    try:
        return fn()
    except KnitcapError:
        raise
    except (ValueError, TypeError, KeyError, IndexError, AttributeError, sqlite3.Error) as exc:
        msg = " ".join(str(exc).split())[:160] or type(exc).__name__
        raise StoreError(
            f"{store.path}: {what} cannot be read ({msg}); the store is damaged, the console does not use it"
        ) from None


def head_of(data: Any, fallback: HeadModel | None, source: str) -> HeadModel | None:
    """The head of a ``knitcap.head/1`` document, or ``fallback`` for None."""
    if data is None:
        return fallback
    return HeadModel.from_dict(data, source=source)


def summaries(store: Store) -> list[dict[str, Any]]:
    """The store's robot sessions, newest last, each with its rollout count and configuration."""
    out = []
    for s in read(store, "the sessions", store.sessions):
        if s.world != ROBOT_WORLD:
            continue
        cfg = read(store, f"session {s.id}'s configuration", lambda s=s: SessionConfig.from_dict(s.config))
        rollouts = read(store, f"session {s.id}'s rollouts", lambda s=s: store.rollouts(s.id))
        out.append(
            {
                "id": s.id,
                "status": s.status,
                "stop_reason": s.stop_reason,
                "solved": s.solved,
                "created_at": s.created_at,
                "rollouts": sum(r.status == "done" for r in rollouts),
                "n_controls": cfg.n_controls,
                "sigma0": cfg.sigma0,
                "surrogate": cfg.surrogate.name,
                "lambda": cfg.lam,
            }
        )
    return out


def detail(store: Store, sid: int) -> dict[str, Any]:
    """Robot session ``sid``'s summary with its rollouts (rows as in the CSV export)."""
    match = [s for s in summaries(store) if s["id"] == sid]
    if not match:
        raise NotFound(f"no robot session {sid}")
    rows = read(store, f"session {sid}'s rollouts", lambda: store.rollouts(sid))
    return {**match[0], "rollout_rows": [r.to_row() for r in rows]}


def batch_jobs(session: LearningSession) -> list[Job]:
    """The session's planned rollouts not yet reported, as queued jobs (the learning queue)."""
    return [
        Job(
            rollout_key(c.rollout_id),
            "rollout",
            np.asarray(c.controls, float),
            int(c.seed),
            rollout_id=c.rollout_id,
            generation=c.generation,
            position=c.position,
        )
        for c in session.next_candidates()
    ]


def labelled_rollout(store: Store, session_id: int, rid: int) -> Job:
    """Rollout ``rid`` of session ``session_id``, labelled and no longer in the batch, as a job
    (a repeated label of it is then idempotent); :class:`NotFound` for any other rollout."""
    try:
        rec = store.rollout(rid)
    except KnitcapError:
        raise NotFound(f"no rollout {rid}") from None
    if rec.session_id != session_id:
        raise NotFound(f"rollout {rid} belongs to session {rec.session_id}, not the open one")
    if rec.status != "done":
        raise NotFound(f"rollout {rid} is not in the current batch")
    return Job(
        rollout_key(rid),
        "rollout",
        np.asarray(rec.controls, float),
        rec.seed,
        rollout_id=rid,
        generation=rec.gen,
        position=rec.pos,
        phase="labelled",
        label=rec.outcome,
        f=rec.f,
    )


def config_from(params: Mapping[str, Any]) -> SessionConfig:
    """The configuration of a new robot session from flat parameters (None: the default; a
    blank seed is drawn); the stop rule is :data:`STOP_RULE`."""
    flat = {k: v for k, v in params.items() if v is not None}
    rule = flat.pop("stop_rule", STOP_RULE)
    if rule != STOP_RULE:
        raise KnitcapError(f"a robot session's stop rule is {STOP_RULE} (§VII-C), got {rule!r}")
    flat["seed"] = seeds.resolve(flat.get("seed"), "seed")  # the one seed rule: given, or drawn
    return SessionConfig.from_flat({**flat, "stop_rule": STOP_RULE})


def create(
    store: Store,
    driver: RobotDriver,
    params: Mapping[str, Any],
    *,
    head: HeadModel,
    duration: float,
    samples: int,
) -> LearningSession:
    """A new robot session in ``store`` (module docstring); ``head`` is the head its trajectories
    are made for."""
    config = config_from(params)
    world_params = {"head": head.to_dict(), "duration": duration, "samples": samples}
    return LearningSession.create(
        RobotWorld(driver), config, store, world_name=ROBOT_WORLD, world_params=world_params
    )


def lease(store: Store, sid: int) -> None:
    """Take robot session ``sid``'s writer lease (:mod:`knitcap.store.lease`): one console drives a
    session at a time; while another live process holds it this is a
    :class:`~knitcap.console.errors.ConsoleConflict` that names it (a killed one is taken over)."""
    try:
        store.acquire(int(sid))
    except StoreError as exc:
        raise ConsoleConflict(str(exc)) from None


def resume(
    store: Store, sid: int, driver: RobotDriver, fallback: HeadModel | None
) -> tuple[LearningSession, HeadModel | None]:
    """Stored robot session ``sid`` resumed, with its head (``fallback`` for a session without one)."""
    try:
        rec = store.session(int(sid))
    except StoreError as exc:
        if "no session" in str(exc):
            raise NotFound(f"no session {sid}") from None
        raise
    except (ValueError, TypeError, KeyError, sqlite3.Error):
        read(store, f"session {sid}", lambda: store.session(int(sid)))
        raise  # pragma: no cover - read() raised
    if rec.world != ROBOT_WORLD:
        raise NotFound(f"session {sid} is a {rec.world} session, not a robot session")
    lease(store, sid)  # one console per session
    params = rec.world_params
    if not isinstance(params, dict):
        raise StoreError(
            f"{store.path}: session {sid}'s world parameters are not a JSON object; the store is damaged"
        )
    try:
        head = head_of(params.get("head"), fallback, f"session {sid}'s stored head")
    except KnitcapError as exc:
        raise StoreError(f"{store.path}: {exc}; the console does not use this session") from None
    session = read(
        store, f"session {sid}", lambda: LearningSession.resume(store, int(sid), world=RobotWorld(driver))
    )
    return session, head
