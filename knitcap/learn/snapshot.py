"""A session's engine snapshot (the optimizer and the surrogate's learnt state), as stored per generation.

Format 2 (written now) is explicit: a pickle of a plain dict ::

    {"format": "knitcap.engine/2",
     "optimizer": ActiveCMA,             # its own explicit state: pycma's object and a RandomState
     "surrogate": {"name": str, "state": {...}}}   # Surrogate.state(): arrays, numbers, pycma objects

so that moving or renaming a class of ours never breaks a stored session: the strategy is rebuilt
from the session's configuration and given its state back. Reading uses a restricted unpickler
that resolves only pycma's, NumPy's and the standard library's classes and ours by an explicit
table (a snapshot is still a pickle: open only stores you trust).

Format 1 (stores written before the redesign) was a pickle of ``{"optimizer": ActiveCMA,
"surrogate": <the strategy object>}`` with the classes of ``knitcap.learn.surrogate`` and
``knitcap.learn.failure_structure``. It is read through the same table, mapping those classes to
placeholders whose attributes are then moved into today's strategies (the kNN model's points, the
LQ model, the failure model's rollouts, replayed), so that an old session resumes: bit-exactly on
a machine that rounds as the writer's did, else within ``knitcap.learn.loop.REPLAY_RTOL``.
"""

from __future__ import annotations

import io
import pickle
from typing import Any

import numpy as np

from knitcap.errors import StoreError
from knitcap.learn.config import SessionConfig
from knitcap.learn.optimizer import ActiveCMA
from knitcap.learn.surrogates import Surrogate, make_surrogate

FORMAT = "knitcap.engine/2"
_SAFE_PREFIXES = ("cma.", "numpy", "builtins", "collections", "copyreg", "_codecs", "functools", "math")


class _Legacy:
    """An object of a class the redesign removed: only its attributes are kept."""

    def __setstate__(self, state: Any) -> None:
        if isinstance(state, tuple) and len(state) == 2:  # (dict, slots)
            state = {**(state[0] or {}), **(state[1] or {})}
        self.__dict__.update(state or {})


_LEGACY_MODULES = ("knitcap.learn.surrogate", "knitcap.learn.failure_structure")


class _Unpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str) -> Any:
        if module == "knitcap.learn.optimizer" and name == "ActiveCMA":
            return ActiveCMA
        if module in _LEGACY_MODULES:
            return type(name, (_Legacy,), {})
        if module.startswith(_SAFE_PREFIXES) or module in ("cma",):
            return super().find_class(module, name)
        raise pickle.UnpicklingError(f"a snapshot may not hold {module}.{name}")


def encode(optimizer: ActiveCMA, surrogate: Surrogate) -> bytes:
    """The snapshot of an engine (format 2)."""
    data = {
        "format": FORMAT,
        "optimizer": optimizer,
        "surrogate": {"name": surrogate.name, "state": surrogate.state()},
    }
    return pickle.dumps(data, protocol=pickle.HIGHEST_PROTOCOL)


def decode(blob: bytes, config: SessionConfig) -> tuple[ActiveCMA, Surrogate]:
    """The optimizer and the surrogate of a snapshot (format 2 or 1) for a session with
    ``config``; a damaged or foreign snapshot is a :class:`~knitcap.errors.StoreError`."""
    try:
        data = _Unpickler(io.BytesIO(blob)).load()
    except Exception as exc:  # a damaged or foreign pickle: any exception at all
        raise StoreError(f"the optimizer snapshot cannot be read ({type(exc).__name__}: {exc})") from None
    if not isinstance(data, dict) or not isinstance(data.get("optimizer"), ActiveCMA):
        raise StoreError("the snapshot is not a knitcap engine state")
    surrogate = make_surrogate(config.surrogate, c_contact=config.c_contact)
    try:
        if data.get("format") == FORMAT:
            sur = data.get("surrogate") or {}
            if sur.get("name") != surrogate.name:
                raise StoreError(
                    f"the snapshot is of the surrogate {sur.get('name')!r}, "
                    f"the session's is {surrogate.name!r}"
                )
            surrogate.restore(dict(sur.get("state") or {}))
        else:
            _restore_legacy(surrogate, data.get("surrogate"))
    except StoreError:
        raise
    except Exception as exc:
        raise StoreError(
            f"the snapshot's surrogate state cannot be used ({type(exc).__name__}: {exc})"
        ) from None
    return data["optimizer"], surrogate


def _restore_legacy(surrogate: Surrogate, old: Any) -> None:
    """Move a format-1 strategy's attributes into today's strategy."""
    if not isinstance(old, _Legacy):
        raise StoreError("the snapshot's surrogate is not a knitcap strategy")
    name = surrogate.name
    if name in ("preselect", "replace"):
        model = old.__dict__["model"].__dict__
        x = np.stack(model["_x"]) if model["_x"] else np.zeros((0, 0))
        surrogate.restore({"model": {"k": model["k"], "x": x, "f": np.asarray(model["_f"], dtype=float)}})
    elif name == "lq":
        surrogate.restore({"model": old.__dict__["model"]})
    elif name == "failure-structure":
        m = old.__dict__.get("model")
        if m is None:
            surrogate.restore(
                {"n": None, "records": None, "injected_total": old.__dict__.get("injected_total", 0)}
            )
        else:
            md = m.__dict__
            records = {
                "x": np.stack(md["x"]) if md["x"] else np.zeros((0, int(md["n"]))),
                "label": np.asarray(md["label"], dtype=np.int8),
                "theta_fail": np.asarray(md["theta_fail"], dtype=float),
                "f": np.asarray(md["f"], dtype=float),
            }
            surrogate.restore(
                {
                    "n": int(md["n"]),
                    "records": records,
                    "injected_total": old.__dict__.get("injected_total", 0),
                }
            )
    elif name != "none":  # pragma: no cover - every strategy of format 1 is handled above
        raise StoreError(f"no conversion of a format-1 snapshot of {name!r}")
