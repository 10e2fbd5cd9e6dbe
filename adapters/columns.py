"""Many instances of a slots dataclass at once, from columns of field values.

A frozen dataclass's ``__init__`` sets each field through ``object.__setattr__`` (about
1.5 µs for :class:`fusion.types.ImuSample` here); :class:`ColumnBuilder` makes the instances
with ``object.__new__`` and fills one field of all of them at a time with the field's slot
descriptor (``map`` over the column, in C): a quarter of the cost, and the instances are
the same (same type, equal, same ``repr``, every slot set). It applies only to a
``slots=True`` dataclass without ``__post_init__``; for any other class ``build`` calls the
constructor, so a change of the class costs speed, never correctness.
"""

from __future__ import annotations

import dataclasses
import types
from collections import deque
from collections.abc import Callable
from itertools import repeat
from typing import Any, Generic, TypeVar

T = TypeVar("T")
_new = object.__new__
_consume: Callable[[Any], None] = deque(maxlen=0).extend


class ColumnBuilder(Generic[T]):
    """``build(n, name=column_or_constant, ...)``: ``n`` instances of ``cls``.

    A column is a list or tuple of ``n`` values; anything else is a constant for all ``n``.
    A field left out takes its default (a ``default_factory`` is called once per instance).
    """

    def __init__(self, cls: type[T]) -> None:
        self.cls = cls
        self.fields = dataclasses.fields(cls)  # type: ignore[arg-type]
        self.names = tuple(f.name for f in self.fields)
        self._setters: list[Callable[[Any, Any], None]] | None = None
        slots = all(isinstance(cls.__dict__.get(n), types.MemberDescriptorType) for n in self.names)
        if slots and not hasattr(cls, "__post_init__"):
            self._setters = [cls.__dict__[n].__set__ for n in self.names]

    def build(self, n: int, **columns: Any) -> list[T]:
        unknown = set(columns) - set(self.names)
        if unknown:
            raise TypeError(f"{self.cls.__name__} has no field {sorted(unknown)}")
        cols: list[Any] = []
        for f in self.fields:
            if f.name in columns:
                v = columns[f.name]
                if isinstance(v, list | tuple):
                    if len(v) != n:
                        raise ValueError(f"column {f.name}: {len(v)} values for {n}")
                    cols.append(v)
                else:
                    cols.append(repeat(v, n))
            elif f.default is not dataclasses.MISSING:
                cols.append(repeat(f.default, n))
            elif f.default_factory is not dataclasses.MISSING:
                cols.append([f.default_factory() for _ in range(n)])
            else:
                raise TypeError(f"{self.cls.__name__}: no value for field {f.name!r}")
        setters = self._setters
        if setters is None:
            return list(map(self.cls, *cols))
        objs: list[T] = list(map(_new, repeat(self.cls, n)))
        for setter, col in zip(setters, cols, strict=True):
            _consume(map(setter, objs, col))
        return objs
