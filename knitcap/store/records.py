"""The store's records and the checked decoding of its rows.

Every value read from the file is checked for its type before it reaches a caller: a row damaged
by hand, by a disk or by another program (bad JSON in any column, a ``null`` mean, a text where a
number belongs, NaN) raises one :class:`~knitcap.errors.StoreError` line that names the session,
the table and the field, e.g. ``session 3 in s.sqlite is damaged: generations.mean of generation 2
is null, not a list of numbers``; nothing is ever written in answer.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

from knitcap.errors import StoreError


@dataclass(frozen=True)
class SessionRecord:
    """A stored session."""

    id: int
    created_at: str
    updated_at: str
    world: str
    world_params: dict[str, Any]
    world_details: dict[str, Any]
    config: dict[str, Any]
    status: str
    stop_reason: str | None
    solved: bool
    result: dict[str, Any] | None

    @property
    def finished(self) -> bool:
        return self.status == "finished"


@dataclass(frozen=True)
class RolloutRecord:
    """A stored rollout (``status`` "pending" until its outcome is reported)."""

    id: int
    session_id: int
    gen: int
    batch: int
    pos: int
    rollout_index: int
    seed: int
    controls: list[float]
    status: str
    outcome: str | None
    theta_fail: float | None
    phi_mean: float | None
    f: float | None
    details: dict[str, Any] | None
    planned_at: str
    started_at: str | None
    finished_at: str | None

    def to_row(self) -> dict[str, Any]:
        """A flat row for exports (one column per control point)."""
        row: dict[str, Any] = {
            "session": self.session_id,
            "rollout": self.rollout_index,
            "id": self.id,
            "generation": self.gen,
            "batch": self.batch,
            "position": self.pos,
            "seed": self.seed,
        }
        for i, c in enumerate(self.controls):
            row[f"p{i + 1}"] = c
        row.update(
            {
                "status": self.status,
                "outcome": self.outcome,
                "theta_fail": self.theta_fail,
                "phi_mean": self.phi_mean,
                "f": self.f,
                "details": json.dumps(self.details) if self.details is not None else None,
                "planned_at": self.planned_at,
                "started_at": self.started_at,
                "finished_at": self.finished_at,
            }
        )
        return row


@dataclass(frozen=True)
class GenerationRecord:
    """A stored generation (without its snapshot)."""

    session_id: int
    gen: int
    finished_at: str
    told: bool
    mean: list[float]
    sigma: float
    told_f: list[float]
    n_real: int
    n_model: int
    info: dict[str, Any]


def _reject_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a JSON number")


def _short(raw: Any, limit: int = 40) -> str:
    text = repr(raw)
    return text if len(text) <= limit else text[: limit - 3] + "..."


class RowDecoder:
    """Checked access to the columns of one row; errors name the session, table, field and row."""

    def __init__(self, store_name: str, session: Any, table: str, where: str = "") -> None:
        self.store_name, self.session, self.table, self.where = store_name, session, table, where

    def fail(self, field: str, problem: str) -> StoreError:
        return StoreError(
            f"session {self.session} in {self.store_name} is damaged: {self.table}.{field}"
            f"{self.where} {problem}; nothing was changed (restore the store from a backup, or use "
            "the other sessions)"
        )

    def json(self, field: str, raw: Any, *, nullable: bool = False) -> Any:
        if raw is None:
            if nullable:
                return None
            raise self.fail(field, "is missing (NULL)")
        if isinstance(raw, bytes):
            try:
                raw = raw.decode("utf-8")
            except UnicodeDecodeError:
                raise self.fail(field, "is not UTF-8 text") from None
        if not isinstance(raw, str):
            raise self.fail(field, f"holds {type(raw).__name__} {_short(raw)}, not JSON text")
        try:
            return json.loads(raw, parse_constant=_reject_constant)
        except (ValueError, RecursionError) as exc:
            raise self.fail(field, f"is not valid JSON ({_short(str(exc), 60)})") from None

    def obj(self, field: str, raw: Any, *, nullable: bool = False) -> dict[str, Any] | None:
        value = self.json(field, raw, nullable=nullable)
        if value is None and nullable:
            return None
        if not isinstance(value, dict):
            raise self.fail(field, f"is {_short(value)}, not a JSON object")
        return value

    def numbers(self, field: str, raw: Any, *, nonempty: bool = True) -> list[float]:
        value = self.json(field, raw)
        if not isinstance(value, list) or (nonempty and not value):
            raise self.fail(field, f"is {_short(value)}, not a list of numbers")
        out = []
        for v in value:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise self.fail(field, f"holds {_short(v)}, not a finite number")
            out.append(float(v))
        return out

    def integer(self, field: str, raw: Any, *, nullable: bool = False, low: int | None = None) -> Any:
        if raw is None and nullable:
            return None
        if isinstance(raw, bool) or not isinstance(raw, int):
            raise self.fail(field, f"is {_short(raw)}, not an integer")
        if low is not None and raw < low:
            raise self.fail(field, f"is {raw}, below {low}")
        return raw

    def real(self, field: str, raw: Any, *, nullable: bool = False) -> Any:
        if raw is None:
            if nullable:
                return None
            raise self.fail(field, "is missing (NULL), not a number")
        if isinstance(raw, bool) or not isinstance(raw, (int, float)) or not math.isfinite(raw):
            raise self.fail(field, f"is {_short(raw)}, not a finite number")
        return float(raw)

    def text(self, field: str, raw: Any, *, nullable: bool = False, choices: tuple[str, ...] = ()) -> Any:
        if raw is None and nullable:
            return None
        if not isinstance(raw, str):
            raise self.fail(field, f"is {_short(raw)}, not text")
        if choices and raw not in choices:
            raise self.fail(field, f"is {_short(raw)}, not one of {', '.join(choices)}")
        return raw


def session_from_row(store_name: str, r: tuple[Any, ...]) -> SessionRecord:
    """A checked :class:`SessionRecord` from a ``SELECT * FROM sessions`` row."""
    d = RowDecoder(store_name, r[0], "sessions")
    return SessionRecord(
        id=d.integer("id", r[0], low=1),
        created_at=d.text("created_at", r[1]),
        updated_at=d.text("updated_at", r[2]),
        world=d.text("world", r[3]),
        world_params=d.obj("world_params", r[4]) or {},
        world_details=d.obj("world_details", r[5]) or {},
        config=d.obj("config", r[6]) or {},
        status=d.text("status", r[7], choices=("running", "finished")),
        stop_reason=d.text("stop_reason", r[8], nullable=True),
        solved=bool(d.integer("solved", r[9])),
        result=d.obj("result", r[10], nullable=True),
    )


def generation_from_row(store_name: str, r: tuple[Any, ...]) -> GenerationRecord:
    """A checked :class:`GenerationRecord` from (session_id, gen, finished_at, told, mean, sigma,
    told_f, n_real, n_model, info)."""
    d = RowDecoder(store_name, r[0], "generations", f" of generation {_short(r[1])}")
    return GenerationRecord(
        session_id=r[0],
        gen=d.integer("gen", r[1], low=0),
        finished_at=d.text("finished_at", r[2]),
        told=bool(d.integer("told", r[3])),
        mean=d.numbers("mean", r[4]),
        sigma=d.real("sigma", r[5]),
        told_f=d.numbers("told_f", r[6], nonempty=False),
        n_real=d.integer("n_real", r[7], low=0),
        n_model=d.integer("n_model", r[8], low=0),
        info=d.obj("info", r[9]) or {},
    )


def rollout_from_row(store_name: str, r: tuple[Any, ...]) -> RolloutRecord:
    """A checked :class:`RolloutRecord` from a ``SELECT * FROM rollouts`` row."""
    d = RowDecoder(store_name, r[1], "rollouts", f" of rollout {_short(r[5])} (row id {_short(r[0])})")
    status = d.text("status", r[8], choices=("pending", "done"))
    done = status == "done"
    return RolloutRecord(
        id=d.integer("id", r[0]),
        session_id=r[1],
        gen=d.integer("gen", r[2], low=0),
        batch=d.integer("batch", r[3], low=0),
        pos=d.integer("pos", r[4], low=0),
        rollout_index=d.integer("rollout_index", r[5], low=0),
        seed=d.integer("seed", r[6]),
        controls=d.numbers("controls", r[7]),
        status=status,
        outcome=d.text("outcome", r[9], nullable=not done),
        theta_fail=d.real("theta_fail", r[10], nullable=True),
        phi_mean=d.real("phi_mean", r[11], nullable=not done),
        f=d.real("f", r[12], nullable=not done),
        details=d.obj("details", r[13], nullable=True),
        planned_at=d.text("planned_at", r[14]),
        started_at=d.text("started_at", r[15], nullable=True),
        finished_at=d.text("finished_at", r[16], nullable=not done),
    )
