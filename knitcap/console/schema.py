"""The API's request models, derived from :mod:`knitcap.learn.config` (one default, one validation).

``POST /api/sessions`` takes a :data:`SessionCreate` body: one model per surrogate strategy
(``surrogate`` tells which; absent means :data:`~knitcap.learn.config.DEFAULT_SURROGATE`), each
with the session's own parameters and that strategy's parameters, all built from
:func:`~knitcap.learn.config.session_params` with :func:`pydantic.create_model`. Each field's JSON
schema (type, bounds, choices, default, help) is that of its
:class:`~knitcap.learn.config.Param`, and each value is validated by the Param's own ``check``
(the rule the command line uses too), so a new learner or parameter in ``learn/config.py`` is in
the console without a line here. A blank field is the configuration's default (``popsize``:
4 + floor(3 ln N); ``seed``: drawn and stored). ``stop_rule`` is not a field: a robot session
stops by the majority rule (§VII-C). Unknown keys are refused (422), in the body and in the head.

What JSON Schema cannot say is checked by :class:`~knitcap.learn.config.SessionConfig` and
:class:`~knitcap.head.model.HeadModel` and answered with 400: lambda_pre (or the failure
learner's pool) below lambda, x0_low above x0_high, a head whose rotation is not a rotation or
whose size is not a human head's.

:func:`params_view` describes the same parameters for the page's set-up form (``GET
/api/session-params``), with each default as people write it (``pi/8``).
"""

from __future__ import annotations

from typing import Annotated, Any, Literal, Union

from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Discriminator,
    Field,
    RootModel,
    Tag,
    WithJsonSchema,
    create_model,
)

from knitcap.checks import SEED_MAX
from knitcap.console.evaluation import EVALUATION_TRIALS, POLICIES, TRIALS_MAX, check_trials
from knitcap.errors import KnitcapError
from knitcap.learn.config import (
    DEFAULT_SURROGATE,
    SURROGATE_PARAM,
    SURROGATE_SETTINGS,
    Param,
    session_params,
    surrogates_taking,
)
from knitcap.outcome import LABELS

NOT_IN_REQUESTS = ("stop_rule", "surrogate")
"""Session parameters that are not fields of the request: the stop rule is the robot's
(majority), the surrogate is the discriminator of the strategy models."""
FORBID = ConfigDict(extra="forbid")


def param_schema(p: Param) -> dict[str, Any]:
    """The JSON schema of a :class:`Param`'s value: its type, bounds or choices."""
    if p.seed:
        out: dict[str, Any] = {"type": "integer", "minimum": 0, "maximum": SEED_MAX}
    elif p.choices is not None:
        out = {"type": "string", "enum": list(p.choices)}
    elif p.kind is int:
        out = {"type": "integer"}
    elif p.kind is float:
        out = {"type": "number"}
    else:
        out = {"type": "string"}
    if p.kind in (int, float) and not p.seed:
        if p.low is not None:
            out["exclusiveMinimum" if p.low_open else "minimum"] = p.low if p.kind is float else int(p.low)
        if p.high is not None:
            out["exclusiveMaximum" if p.high_open else "maximum"] = p.high if p.kind is float else int(p.high)
    return out


def _checker(p: Param) -> BeforeValidator:
    def check(value: Any) -> Any:
        if value is None and p.seed:
            return None  # a blank seed: drawn when the session is made
        try:
            return p.check(value)
        except KnitcapError as exc:
            raise ValueError(str(exc)) from None

    return BeforeValidator(check)


def _python_type(p: Param) -> Any:
    return {int: int, float: float}.get(p.kind, str)


def _field(p: Param) -> tuple[Any, Any]:
    """A request field of ``p``: validated by ``p.check``, documented by :func:`param_schema`."""
    schema = param_schema(p)
    typ: Any = _python_type(p)
    blank = p.optional or p.seed
    if blank:
        schema = {"anyOf": [schema, {"type": "null"}]}
        typ = typ | None
    annotated = Annotated[typ, _checker(p), WithJsonSchema(schema)]
    if p.seed:
        help_text, default = f"{p.help} (blank: drawn at random, then stored with the session)", None
    elif p.default_text in p.help:
        help_text, default = p.help, p.default
    else:
        help_text, default = f"{p.help} (default: {p.default_text})", p.default
    return annotated, Field(default=None, description=help_text, json_schema_extra={"default": default})


LENGTH_MAX = 1e4
"""The largest coordinate of a head document (10 km in metres, 10 m in millimetres)."""
Finite = Annotated[float, Field(allow_inf_nan=False)]
Length = Annotated[float, Field(ge=-LENGTH_MAX, le=LENGTH_MAX, allow_inf_nan=False)]
Vector3 = Annotated[list[Length], Field(min_length=3, max_length=3)]
Unit = Annotated[float, Field(ge=-1.0, le=1.0, allow_inf_nan=False)]  # an entry of a rotation matrix


class HeadPlane(BaseModel):
    """The head's symmetry plane: a point and its normal (the head file's lengths' units)."""

    model_config = FORBID
    point: Vector3
    normal: Vector3


class HeadDocument(BaseModel):
    """A ``knitcap.head/1`` document (:mod:`knitcap.head.model`): the ellipsoid (centre C, the
    rotation head2world with columns u, v, w, the semi-axes a, b, c) in ``units``, and the keys
    knitcap's own head files carry. Any other key is refused (a typo must not be ignored)."""

    model_config = FORBID
    schema_: Literal["knitcap.head/1"] = Field(alias="schema")
    units: Literal["m", "mm"] = Field("m", description="the units of every length (a file without: metres)")
    frame_id: str = Field("world", max_length=256, description="the frame of every coordinate")
    center: Vector3 = Field(description="C, the ellipsoid's centre")
    rotation: Annotated[
        list[Annotated[list[Unit], Field(min_length=3, max_length=3)]], Field(min_length=3, max_length=3)
    ] = Field(description="head2world: a rotation matrix whose columns are u, v, w")
    semi_axes: Annotated[
        list[Annotated[float, Field(gt=0, le=LENGTH_MAX, allow_inf_nan=False)]],
        Field(min_length=3, max_length=3),
    ] = Field(description="a, b, c: ear to ear, back to face, up")
    alpha: Finite | None = Field(None, description="written with the rotation; the rotation is what is read")
    beta: Finite | None = None
    gamma: Finite | None = None
    nose_tip: Vector3 | None = None
    symmetry_plane: HeadPlane | None = None
    source: str | None = Field(None, max_length=256)
    scale: Finite | None = None
    rmsd_upper_head: Finite | None = None
    rmsd_history: list[Finite] | None = None
    initial: dict[str, Any] | None = Field(None, description="fit-head: the initial ellipsoid")
    fit: dict[str, Any] | None = Field(None, description="fit-head: how the head was fitted")

    def document(self) -> dict[str, Any]:
        """The head as :meth:`HeadModel.from_dict <knitcap.head.model.HeadModel.from_dict>` reads it."""
        return self.model_dump(by_alias=True, exclude_unset=True) | {"schema": "knitcap.head/1"}


def _strategy_model(name: str) -> type[BaseModel]:
    fields: dict[str, Any] = {}
    for p in session_params():
        if p.name in NOT_IN_REQUESTS:
            continue
        takers = surrogates_taking(p.name)
        if takers and name not in takers:
            continue
        fields[p.name] = _field(p)
    settings = SURROGATE_SETTINGS[name]
    tag = Literal[name]  # type: ignore[valid-type]
    doc = f"{SURROGATE_PARAM.help}: {name}, {settings.description}"
    if name == DEFAULT_SURROGATE:
        fields["surrogate"] = (tag, Field(name, description=f"{doc} (the default)"))
    else:
        fields["surrogate"] = (tag, Field(description=doc))
    fields["head"] = (
        HeadDocument | None,
        Field(None, description="the head the trajectories are made for (blank: the console's head)"),
    )
    title = "".join(w.capitalize() for w in name.replace("-", " ").split())
    return create_model(  # type: ignore[call-overload, no-any-return]
        f"SessionCreate{title}",
        __config__=FORBID,
        __doc__=f"A new robot session with the surrogate {name} ({settings.description}).",
        **fields,
    )


def _which(value: Any) -> str | None:
    if isinstance(value, dict):
        name = value.get("surrogate", DEFAULT_SURROGATE)
        return name if isinstance(name, str) else None
    name = getattr(value, "surrogate", None)
    return name if isinstance(name, str) else None


STRATEGY_MODELS: dict[str, type[BaseModel]] = {name: _strategy_model(name) for name in SURROGATE_SETTINGS}


class SessionCreate(RootModel):  # type: ignore[type-arg]
    """A new robot session: the session's parameters and one surrogate strategy's (module docstring)."""

    root: Annotated[
        Union[tuple(Annotated[m, Tag(n)] for n, m in STRATEGY_MODELS.items())],  # type: ignore[valid-type]  # noqa: UP007
        Discriminator(_which),
    ]

    def params(self) -> dict[str, Any]:
        """The flat parameters given (blank ones left out) and ``head`` (a document or None)."""
        body = self.root
        out = body.model_dump(exclude_unset=True, exclude={"head"})
        out["surrogate"] = body.surrogate
        out["head"] = None if body.head is None else body.head.document()
        return out


class LabelRequest(BaseModel):
    """The operator's verdict on an executed rollout (§VII-C)."""

    model_config = FORBID
    label: Literal[LABELS]  # type: ignore[valid-type]


class EvaluationRequest(BaseModel):
    """Run a policy ``trials`` times: the optimizer's mean ("mean", the optimized policy) or the
    best labelled rollout's policy ("best")."""

    model_config = FORBID
    trials: Annotated[
        int,
        BeforeValidator(lambda v: _valid(check_trials, v)),
        WithJsonSchema({"type": "integer", "minimum": 1, "maximum": TRIALS_MAX}),
    ] = Field(EVALUATION_TRIALS, description=f"how many times (default {EVALUATION_TRIALS}, §VII-C)")
    policy: Literal[POLICIES] = "mean"  # type: ignore[valid-type]


def _valid(check: Any, value: Any) -> Any:
    try:
        return check(value)
    except KnitcapError as exc:
        raise ValueError(str(exc)) from None


class Problem(BaseModel):
    """An error: ``detail`` says what was wrong (a list of the fields' errors for 422)."""

    detail: str | list[dict[str, Any]]


def params_view() -> list[dict[str, Any]]:
    """Every session parameter of the request, for the page's set-up form: name, kind, default
    (and as people write it), bounds, choices, help, whether blank is allowed, the strategies
    that take it (none: a parameter of every session)."""
    out = []
    for p in session_params():
        if p.name == "stop_rule":
            continue
        schema = param_schema(p)
        out.append(
            {
                "name": p.name,
                "kind": "int" if p.kind is int else "float" if p.kind is float else "str",
                "default": None if p.seed else p.default,
                "default_text": "random" if p.seed else p.default_text,
                "minimum": schema.get("minimum", schema.get("exclusiveMinimum")),
                "maximum": schema.get("maximum", schema.get("exclusiveMaximum")),
                "exclusive_minimum": "exclusiveMinimum" in schema,
                "exclusive_maximum": "exclusiveMaximum" in schema,
                "choices": list(p.choices) if p.choices is not None else None,
                "help": p.help,
                "blank": p.optional or p.seed,
                "surrogates": list(surrogates_taking(p.name)),
            }
        )
    return out


def surrogates_view() -> list[dict[str, Any]]:
    """The surrogate strategies: name, description, the default one."""
    return [
        {"name": n, "description": s.description, "default": n == DEFAULT_SURROGATE}
        for n, s in SURROGATE_SETTINGS.items()
    ]
