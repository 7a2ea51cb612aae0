"""The configuration of a learning session: every default and every bound, defined once (§V, §VII-B).

:class:`SessionConfig` holds what defines a session besides its world: the policy space (N), the
optimizer (sigma0, lambda), the objective (c_contact), the surrogate strategy with its own settings
(:class:`SurrogateSpec`: a name and one settings object, as pycma's ``fitness_models`` has a
settings class per strategy), the seed, the budget and the stop rule. The defaults are the paper's
choices (§VII-B: N = 6, c_contact = 0.1, sigma0 = pi/8, kNN preselection with lambda_pre = 60 and
k = 2, a budget of 300 rollouts).

Every field carries a :class:`Param` (its type, default, bounds, help text and how people write its
default, e.g. ``pi/8``). The command line (``knitcap learn``) and the console's request model are
derived from :func:`session_params`, the flat list of these parameters, so that every learner and
parameter is available everywhere with one default and one validation. Flat names: the session's
fields, ``surrogate`` (the strategy's name) and each strategy's parameters under their flat names
(``k``, ``lambda_pre``, ``replace_fraction``, ``failure_window``, ...); :meth:`SessionConfig.from_flat`
and :meth:`SessionConfig.to_flat` convert.

Adding a surrogate strategy: a settings dataclass in :mod:`knitcap.learn.strategy_settings` (fields
with :class:`Param` metadata, flat names unique or shared with an identical meaning), its name in
:data:`SURROGATE_SETTINGS`, and the strategy in :mod:`knitcap.learn.surrogates`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from knitcap import seeds
from knitcap.errors import KnitcapError, StoreError
from knitcap.learn.params import Param, Settings, params_of
from knitcap.learn.strategy_settings import (  # re-exported
    DEFAULT_SURROGATE,
    LAMBDA_MAX,
    PHI_MAX,
    SURROGATE_SETTINGS,
    SURROGATES,
    FailureSettings,
    LQSettings,
    NoneSettings,
    PreselectSettings,
    ReplaceSettings,
)
from knitcap.outcome import C_CONTACT

FloatArray = NDArray[np.float64]


def default_popsize(n: int) -> int:
    """CMA-ES's default population size 4 + floor(3 ln N) (9 for N = 6)."""
    return 4 + int(3 * math.log(n))


CONFIG_SCHEMA = "knitcap.session-config/2"
CONFIG_SCHEMA_V1 = "knitcap.session-config/1"
STOP_RULES = ("auto", "success-region", "majority", "budget")
N_MAX = 20
ROLLOUTS_MAX = 100_000


@dataclass(frozen=True)
class SurrogateSpec:
    """A surrogate strategy: its name and its settings (see :data:`SURROGATE_SETTINGS`)."""

    name: str = DEFAULT_SURROGATE
    settings: Settings = field(default_factory=PreselectSettings)

    def __post_init__(self) -> None:
        cls = SURROGATE_SETTINGS.get(self.name)
        if cls is None:
            raise KnitcapError(f"unknown surrogate {self.name!r}; choose one of {', '.join(SURROGATES)}")
        if not isinstance(self.settings, cls):
            raise KnitcapError(
                f"the surrogate {self.name} needs {cls.__name__}, got {type(self.settings).__name__}"
            )

    @classmethod
    def of(cls, name: str, **flat: Any) -> SurrogateSpec:
        """The strategy ``name`` with some of its parameters given by flat name (the rest default)."""
        st = SURROGATE_SETTINGS.get(name)
        if st is None:
            raise KnitcapError(f"unknown surrogate {name!r}; choose one of {', '.join(SURROGATES)}")
        mapping = st.field_of()
        unknown = sorted(set(flat) - set(mapping))
        if unknown:
            takes = ", ".join(mapping) or "no parameters"
            raise KnitcapError(f"the surrogate {name} does not take {', '.join(unknown)} (it takes {takes})")
        return cls(name, st(**{mapping[k]: v for k, v in flat.items()}))

    @property
    def params(self) -> dict[str, Any]:
        """The settings by flat name."""
        return self.settings.to_flat()


SESSION_PARAMS: tuple[Param, ...] = (
    Param(
        "n_controls",
        int,
        6,
        "N, the number of B-spline control points",
        4,
        N_MAX,
        flag="--n-controls",
        short="-N",
    ),
    Param(
        "sigma0",
        float,
        math.pi / 8,
        "initial CMA-ES step size (rad)",
        0.0,
        math.pi,
        low_open=True,
        display="pi/8",
    ),
    Param(
        "popsize",
        int,
        None,
        "lambda, the rollouts per generation",
        2,
        LAMBDA_MAX,
        optional=True,
        flag="--lambda",
        display="4 + floor(3 ln N)",
    ),
    Param("c_contact", float, C_CONTACT, "c_contact of eq. (6)", 0.0, 1.0),
    Param("seed", int, 0, "session seed", seed=True),
    Param("max_rollouts", int, 300, "budget of real rollouts", 1, ROLLOUTS_MAX),
    Param(
        "stop_rule",
        str,
        "auto",
        "success-region (the toy), majority (the robot), budget, or auto",
        choices=STOP_RULES,
    ),
    Param(
        "x0_low",
        float,
        1.0,
        "the random initial mean's control points are uniform in [x0_low, x0_high]",
        0.0,
        PHI_MAX,
    ),
    Param("x0_high", float, 1.5, "upper end of the random initial mean's range", 0.0, PHI_MAX),
)
SURROGATE_PARAM = Param("surrogate", str, DEFAULT_SURROGATE, "the surrogate strategy", choices=SURROGATES)


def session_params() -> tuple[Param, ...]:
    """Every flat parameter of a session: its own fields, ``surrogate``, then each strategy's
    parameters once (shared flat names, such as ``k``, have one definition)."""
    out: dict[str, Param] = {p.name: p for p in SESSION_PARAMS}
    out[SURROGATE_PARAM.name] = SURROGATE_PARAM
    for st in SURROGATE_SETTINGS.values():
        for p in params_of(st):
            if p.name in out and out[p.name] != p:
                raise AssertionError(f"two definitions of the parameter {p.name}")  # pragma: no cover
            out[p.name] = p
    return tuple(out.values())


def surrogates_taking(name: str) -> tuple[str, ...]:
    """The strategies that take the flat parameter ``name``."""
    return tuple(s for s, st in SURROGATE_SETTINGS.items() if name in st.field_of())


_SESSION_BY_NAME = {p.name: p for p in SESSION_PARAMS}


@dataclass(frozen=True)
class SessionConfig:
    """Everything that defines a session besides the world (module docstring; defaults: the
    paper's). Construction validates every field (one-line :class:`KnitcapError` naming the bound)."""

    n_controls: int = 6
    sigma0: float = math.pi / 8
    popsize: int | None = None
    surrogate: SurrogateSpec = field(default_factory=SurrogateSpec)
    c_contact: float = C_CONTACT
    seed: int = 0
    max_rollouts: int = 300
    stop_rule: str = "auto"
    x0: tuple[float, ...] | None = None
    x0_low: float = 1.0
    x0_high: float = 1.5

    def __post_init__(self) -> None:
        for name, p in _SESSION_BY_NAME.items():
            object.__setattr__(self, name, p.check(getattr(self, name)))
        if isinstance(self.surrogate, str):  # a name alone: the strategy's defaults
            object.__setattr__(self, "surrogate", SurrogateSpec.of(self.surrogate))
        if not isinstance(self.surrogate, SurrogateSpec):
            raise KnitcapError(f"surrogate must be a SurrogateSpec or a name, got {self.surrogate!r}")
        if not self.x0_low <= self.x0_high:
            raise KnitcapError(
                f"x0 range must satisfy 0 <= low <= high <= pi/2, got [{self.x0_low}, {self.x0_high}]"
            )
        self.surrogate.settings.check_population(self.lam)
        if self.x0 is not None:
            try:
                x0 = tuple(float(v) for v in self.x0)
            except (TypeError, ValueError):
                raise KnitcapError(f"x0 must be {self.n_controls} numbers, got {self.x0!r}") from None
            if len(x0) != self.n_controls:
                raise KnitcapError(f"x0 has {len(x0)} values but N = {self.n_controls}")
            if any(not (math.isfinite(v) and 0.0 <= v <= PHI_MAX) for v in x0):
                raise KnitcapError("x0 must lie in [0, pi/2]")
            object.__setattr__(self, "x0", x0)

    # -- derived ---------------------------------------------------------------------------------
    @property
    def lam(self) -> int:
        """lambda: the given population size or CMA-ES's default 4 + floor(3 ln N) (9 for N = 6)."""
        return default_popsize(self.n_controls) if self.popsize is None else int(self.popsize)

    @property
    def surrogate_name(self) -> str:
        return self.surrogate.name

    def initial_mean(self) -> FloatArray:
        """x0, or a random high, safe mean: each control point uniform in [x0_low, x0_high]
        (stream :data:`~knitcap.learn.seeds.INITIAL_MEAN` of the session seed)."""
        if self.x0 is not None:
            return np.asarray(self.x0, dtype=float)
        rng = seeds.generator(self.seed, seeds.INITIAL_MEAN)
        return rng.uniform(self.x0_low, self.x0_high, self.n_controls)

    def replace(self, **changes: Any) -> SessionConfig:
        """A copy with ``changes`` by flat name; choosing another ``surrogate`` drops the old
        strategy's parameters that the new one does not take."""
        flat = self.to_flat()
        new = changes.get("surrogate", self.surrogate.name)
        if new != self.surrogate.name and isinstance(new, str) and new in SURROGATE_SETTINGS:
            takes = SURROGATE_SETTINGS[new].field_of()
            flat = {
                k: v
                for k, v in flat.items()
                if k in _SESSION_BY_NAME or k in ("x0", "surrogate") or k in takes
            }
        flat.update(changes)
        return SessionConfig.from_flat(flat)

    # -- flat form (CLI, console) ----------------------------------------------------------------
    @classmethod
    def from_flat(
        cls, data: Mapping[str, Any], *, others: str = "error", flags: bool = False
    ) -> SessionConfig:
        """A config from flat names (module docstring). A parameter of another strategy than the
        chosen one is an error (``others="error"``) or dropped (``others="ignore"``, for tables of
        settings that list every strategy's parameters); an unknown name is always an error. With
        ``flags`` the messages name the command-line flags (``--n-controls``) instead."""
        d = dict(data)
        by_name = {p.name: p for p in session_params()}
        for key, value in d.items():
            p = by_name.get(key)
            if p is not None and key != "surrogate":
                d[key] = p.check(value, p.cli_flag if flags else p.name)
        name = d.pop("surrogate", DEFAULT_SURROGATE)
        if isinstance(name, SurrogateSpec):
            spec = name
        else:
            name = SURROGATE_PARAM.check(name, SURROGATE_PARAM.cli_flag if flags else None)
            known = {p.name for p in session_params()} | {"x0"}
            unknown = sorted(k for k in d if k not in known)
            if unknown:
                raise KnitcapError(f"unknown session parameter(s): {', '.join(unknown)}")
            mine = SURROGATE_SETTINGS[name].field_of()
            other = sorted(k for k in d if k not in _SESSION_BY_NAME and k != "x0" and k not in mine)
            if other and others == "ignore":
                for k in other:
                    del d[k]
                other = []
            if other:
                users = ", ".join(f"{k} ({'/'.join(surrogates_taking(k))})" for k in other)
                raise KnitcapError(f"the surrogate {name} does not take {users}")
            spec = SurrogateSpec.of(name, **{k: d.pop(k) for k in list(d) if k in mine})
        return cls(surrogate=spec, **d)

    def to_flat(self) -> dict[str, Any]:
        """The flat form (inverse of :meth:`from_flat`)."""
        out = {name: getattr(self, name) for name in _SESSION_BY_NAME}
        out["surrogate"] = self.surrogate.name
        out.update(self.surrogate.params)
        if self.x0 is not None:
            out["x0"] = list(self.x0)
        return out

    # -- the store's form ------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """JSON for the store: ``schema``, the session's fields, ``surrogate`` {name, params}."""
        d = {name: getattr(self, name) for name in _SESSION_BY_NAME}
        d["x0"] = list(self.x0) if self.x0 is not None else None
        d["surrogate"] = {"name": self.surrogate.name, "params": self.surrogate.params}
        return {"schema": CONFIG_SCHEMA, **d}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> SessionConfig:
        """Read :meth:`to_dict`'s form, or the flat form of schema /1 (stores written before the
        redesign: the surrogate's parameters were top-level fields, ``failure_*`` for the
        failure-structure learner); other keys (``versions``, ...) are ignored."""
        if not isinstance(data, Mapping):
            raise StoreError("the session configuration is not a JSON object")
        schema = data.get("schema")
        try:
            if schema == CONFIG_SCHEMA:
                sur = data.get("surrogate")
                if not isinstance(sur, Mapping):
                    raise StoreError("the session configuration has no surrogate {name, params}")
                flat = {k: data[k] for k in _SESSION_BY_NAME if k in data}
                spec = SurrogateSpec.of(str(sur.get("name")), **dict(sur.get("params") or {}))
            elif schema == CONFIG_SCHEMA_V1:  # the flat names were the field names
                flat = {k: data[k] for k in _SESSION_BY_NAME if k in data}
                name = str(data.get("surrogate", DEFAULT_SURROGATE))
                mine = SURROGATE_SETTINGS[name].field_of() if name in SURROGATE_SETTINGS else {}
                spec = SurrogateSpec.of(name, **{k: data[k] for k in mine if k in data})
            else:
                raise StoreError(f"unknown session configuration schema {schema!r}")
            x0 = data.get("x0")
            return cls(surrogate=spec, x0=None if x0 is None else tuple(x0), **flat)
        except KnitcapError as exc:
            if isinstance(exc, StoreError):
                raise
            raise StoreError(f"the stored session configuration is not valid: {exc}") from None


__all__ = [
    "SURROGATES",
    "SURROGATE_SETTINGS",
    "FailureSettings",
    "LQSettings",
    "NoneSettings",
    "Param",
    "PreselectSettings",
    "ReplaceSettings",
    "SessionConfig",
    "Settings",
    "SurrogateSpec",
    "default_popsize",
    "session_params",
]
