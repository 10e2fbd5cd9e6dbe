"""Samples made without their dataclass ``__init__`` (a decoder's hot path makes a lot of them).

A frozen dataclass's generated ``__init__`` stores each field with ``object.__setattr__``;
for a slotted one that ends in the slot's descriptor, which the decoders can call directly
on a new instance: the same object, in less than half the time. :func:`slot_setters` hands
those descriptors out only for a class that is exactly such a dataclass with the fields
the caller names, in that order, and no ``__post_init__``; for anything else (the class has
changed) it returns None, and :func:`slot_maker` then hands out the class itself.
"""

from __future__ import annotations

import dataclasses
import inspect
import types
from collections.abc import Callable
from typing import Any, TypeVar

Setter = Callable[[Any, Any], None]
T = TypeVar("T")


def slot_setters(cls: type, names: tuple[str, ...]) -> tuple[Setter, ...] | None:
    """Return the ``__set__`` of each of ``cls``'s slots ``names``, or None (see the module)."""
    if not (dataclasses.is_dataclass(cls) and "__slots__" in cls.__dict__):
        return None
    if hasattr(cls, "__post_init__"):
        return None
    fields = dataclasses.fields(cls)
    if tuple(f.name for f in fields) != names or not all(f.init for f in fields):
        return None
    if tuple(inspect.signature(cls.__init__).parameters) != ("self", *names):
        return None
    out: list[Setter] = []
    for name in names:
        d = cls.__dict__.get(name)
        if not isinstance(d, types.MemberDescriptorType):
            return None
        out.append(d.__set__)
    return tuple(out)


def slot_maker(cls: type[T], names: tuple[str, ...]) -> Callable[..., T]:
    """Return ``make(*values)`` giving what ``cls(*values)`` gives, through the slots when
    :func:`slot_setters` allows, else ``cls`` itself. The values are all positional."""
    setters = slot_setters(cls, names)
    if setters is None:
        return cls
    # generated like dataclasses' own __init__: one line per field, no loop
    lines = [f"def make({', '.join(names)}):", "    o = _new(_cls)"]
    lines += [f"    _set{i}(o, {name})" for i, name in enumerate(names)]
    lines.append("    return o")
    env: dict[str, Any] = {"_new": object.__new__, "_cls": cls}
    env.update((f"_set{i}", setter) for i, setter in enumerate(setters))
    exec("\n".join(lines), env)  # the names are the dataclass's own field names
    make: Callable[..., T] = env["make"]
    make.__qualname__ = f"make_{cls.__name__}"
    return make
