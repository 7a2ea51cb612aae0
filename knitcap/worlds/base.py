"""The contract every world keeps (toy, cloth, robot), and the one registry that makes them.

A world turns a policy into an :class:`~knitcap.outcome.Outcome`::

    outcome = world.rollout(policy, seed=seed)

``seed`` drives every random choice of that rollout (the toy's feedback delay, the cloth world's
domain randomisation, a noisy world's label noise); the same policy and seed give the same
outcome. Beside :class:`World`, a world may keep any of these protocols (each runtime-checkable,
so ``isinstance(world, SuccessOracle)`` tells what a world can do):

* :class:`BatchWorld`: ``rollout_batch(policies, seeds)``, the outcomes of a whole generation at
  once (vectorised, or in worker processes), exactly those of a loop over ``rollout``;
* :class:`SuccessOracle`: ``in_success_region(controls)``, whether a policy is known to be a
  success (the toy's stop rule of §VII-B); a world without one is judged by its outcomes;
* :class:`Describable`: ``describe()``, the JSON that defines the world (stored with a session).

Each world states in its docstring, with the same sections as gymnasium's classic-control
environments (*Description*, *Outcome*, *Randomness*, *Parameters*, and *Gymnasium* where it is
one), what it simulates, what counts as success and what is random.

Worlds are made by :func:`make_world` (``make_world("toy", sigma_delay=0.2)``): one signature
for every world, keyword parameters that are plain JSON values (numbers, text, a head as the path
of a ``knitcap.head/1`` file or its JSON object), so that a stored session can rebuild its world
from its name and parameters. A world's factory (its ``from_params`` class method) says which
parameters it takes; any other is a one-line error that names them. ``learn`` knows worlds only
through these protocols; it never imports ``knitcap.worlds``. The protocols themselves are
defined in :mod:`knitcap.contract`, below both learn and worlds (learn needs them too), and
re-exported here.
"""

from __future__ import annotations

import inspect
from typing import Any

from knitcap.contract import BatchWorld, Describable, SuccessOracle, World
from knitcap.errors import KnitcapError
from knitcap.lazy import load_entry

__all__ = [
    "DEFAULT_WORLD",
    "WORLDS",
    "BatchWorld",
    "Describable",
    "SuccessOracle",
    "World",
    "make_world",
    "world_class",
    "world_parameters",
]


WORLDS: dict[str, str] = {
    "toy": "knitcap.worlds.toy:ToyWorld",
    "toy-family": "knitcap.worlds.toy_family:ToyFamilyWorld",
    "cloth": "knitcap.worlds.cloth.world:ClothWorld",
}
"""A world's name to the import path of its class (imported lazily: the toy does not pull in MuJoCo)."""
DEFAULT_WORLD = "toy"
"""The world of every command that takes ``--world`` when none is given (fast, needs no extra)."""


def world_class(name: str) -> Any:
    """The class of the world called ``name``."""
    return load_entry(WORLDS, name, "world")


def world_parameters(name: str) -> tuple[str, ...]:
    """The keyword parameters the world ``name`` takes (its ``from_params`` signature)."""
    factory = world_class(name).from_params
    sig = inspect.signature(factory)
    return tuple(p.name for p in sig.parameters.values() if p.kind is inspect.Parameter.KEYWORD_ONLY)


def make_world(name: str, **params: Any) -> Any:
    """The world ``name`` with ``params`` (module docstring); a parameter it does not take is a
    one-line :class:`~knitcap.errors.KnitcapError` listing those it does."""
    cls = world_class(name)
    takes = world_parameters(name)
    sig = inspect.signature(cls.from_params)
    open_ended = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in sig.parameters.values())
    unknown = sorted(k for k in params if k not in takes)
    if unknown and not open_ended:
        raise KnitcapError(
            f"the {name} world does not take {', '.join(unknown)}; "
            f"it takes {', '.join(takes) or 'no parameters'}"
        )
    return cls.from_params(**params)
