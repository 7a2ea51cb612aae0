"""Gymnasium registration of the knitcap worlds (one-step episodes: the action is the
control-point vector; ``info`` holds the outcome).

gymnasium 1.x no longer reads the ``gymnasium.envs`` entry points (0.26-0.29 did), so the
environments are registered when this module is imported::

    import gymnasium
    import knitcap.worlds.registration  # noqa: F401  (registers knitcap/Toy-v0, knitcap/Cloth-v0)
    env = gymnasium.make("knitcap/Toy-v0")

or, in one line, ``gymnasium.make("knitcap.worlds.registration:knitcap/Toy-v0")``.
"""

from __future__ import annotations

TOY_ID = "knitcap/Toy-v0"
CLOTH_ID = "knitcap/Cloth-v0"


def register_envs() -> None:
    """Register ``knitcap/Toy-v0`` and ``knitcap/Cloth-v0`` (idempotent)."""
    from gymnasium.envs.registration import register, registry

    if TOY_ID not in registry:
        register(id=TOY_ID, entry_point="knitcap.worlds.toy:ToyEnv")
    if CLOTH_ID not in registry:
        register(id=CLOTH_ID, entry_point="knitcap.worlds.cloth.env:ClothEnv")


register_envs()
