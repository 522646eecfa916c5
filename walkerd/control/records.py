"""Frozen records made, and copied with some fields changed, cheaply.

The pure cores hand immutable dataclasses from step to step; ``dataclasses.replace`` makes
each copy through the generated ``__init__`` (every field passed by keyword, defaults and
``field(default_factory=...)`` looked at again), which on the daemon's hot path was a large
share of a tick's CPU time. :func:`evolve` copies the instance's ``__dict__`` instead.
"""

from __future__ import annotations

from typing import Any, TypeVar

_Record = TypeVar("_Record")

_new = object.__new__


def make(cls: type[_Record], **fields: Any) -> _Record:
    """``cls(**fields)`` for a frozen dataclass of the same kind as :func:`evolve`'s, every
    field given: the instance without the generated ``__init__`` (which sets each field
    through ``object.__setattr__``). For the records the hot path makes anew each step."""
    new = _new(cls)
    new.__dict__.update(fields)
    return new


def evolve(obj: _Record, **changes: Any) -> _Record:
    """``dataclasses.replace(obj, **changes)`` for a frozen dataclass without
    ``__post_init__``, ``InitVar`` fields or slots (the records of :mod:`walkerd.control`
    and :mod:`walkerd.daemon.tick`): a copy of ``obj``'s fields with ``changes``, without
    the generated ``__init__``. A name that is not a field raises ``TypeError``."""
    d = obj.__dict__  # (a dataclass instance)
    new = _new(type(obj))
    nd = new.__dict__
    nd.update(d)
    nd.update(changes)
    if len(nd) != len(d):  # a name that is not a field (cheaper than a subset test first)
        fields = obj.__dataclass_fields__  # type: ignore[attr-defined]
        raise TypeError(f"{type(obj).__name__} has no field {sorted(changes.keys() - fields)}")
    return new
