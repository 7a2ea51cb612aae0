"""The SQLite session store (see :mod:`knitcap.store.core`): ``from knitcap.store import Store``."""

from knitcap.store.core import MAX_ID, Store, now
from knitcap.store.lease import Lease
from knitcap.store.records import GenerationRecord, RolloutRecord, SessionRecord
from knitcap.store.schema import APPLICATION_ID, SCHEMA_VERSION, SQLITE_MAGIC

__all__ = [
    "APPLICATION_ID",
    "MAX_ID",
    "SCHEMA_VERSION",
    "SQLITE_MAGIC",
    "GenerationRecord",
    "Lease",
    "RolloutRecord",
    "SessionRecord",
    "Store",
    "now",
]
