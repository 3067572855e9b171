"""A faster ``__init__`` for the frozen, slotted dataclasses built once per packet or tick.

``@dataclass(frozen=True)`` generates an ``__init__`` that stores every field through
``object.__setattr__(self, "name", value)``: a global lookup, a call and a lookup of the
name per field. For a SIP (25 fields) that is about 5 µs on the 2-core machine, more than
decoding it (issue 14). :func:`fast_init` replaces it with one that stores each field through
the slot's own descriptor (``Cls.name.__set__``), which skips the name lookup: the same
instance, the same defaults and default factories, still immutable afterwards
(``FrozenInstanceError``), and ``eq``/``hash``/``repr``/``replace``/``fields`` unchanged.

Use below the dataclass decorator::

    @fast_init
    @dataclass(frozen=True, slots=True)
    class Packet: ...

Only for plain classes: a ``__post_init__``, an ``InitVar``, a ``kw_only`` or an
``init=False`` field is refused (``TypeError``), so the generated code never drops a step.
"""

from __future__ import annotations

import dataclasses
import inspect
import types
from typing import Any, TypeVar

__all__ = ["fast_init"]

T = TypeVar("T")

_NO_DEFAULT: Any = dataclasses.MISSING


class _Factory:
    """Marks an argument whose default comes from a ``default_factory``."""

    __slots__ = ()

    def __repr__(self) -> str:
        return "<factory default>"


_FACTORY = _Factory()


def fast_init(cls: type[T]) -> type[T]:
    """Replace the dataclass ``cls``'s ``__init__`` by one that sets its slots directly."""
    params = getattr(cls, "__dataclass_params__", None)
    if params is None or not params.frozen or not params.init or "__slots__" not in cls.__dict__:
        raise TypeError(f"fast_init: expected a frozen, slotted dataclass, found {cls!r}")
    if hasattr(cls, "__post_init__"):
        raise TypeError(f"fast_init: {cls.__name__} has a __post_init__")
    fields = dataclasses.fields(cls)  # type: ignore[arg-type]  # checked just above
    names: dict[str, Any] = {"_FACTORY": _FACTORY}
    sig: list[str] = []
    body: list[str] = []
    for i, f in enumerate(fields):
        if not f.init or f.kw_only:
            raise TypeError(f"fast_init: {cls.__name__}.{f.name}: init=False/kw_only field")
        slot = getattr(cls, f.name, None)
        if not isinstance(slot, types.MemberDescriptorType):
            raise TypeError(f"fast_init: {cls.__name__}.{f.name} is not a slot")
        names[f"_set{i}"] = slot.__set__   # the slot's member descriptor
        if f.default is not _NO_DEFAULT:
            names[f"_d{i}"] = f.default
            sig.append(f"{f.name}=_d{i}")
        elif f.default_factory is not _NO_DEFAULT:
            names[f"_f{i}"] = f.default_factory
            sig.append(f"{f.name}=_FACTORY")
            body.append(f"    if {f.name} is _FACTORY:\n        {f.name} = _f{i}()")
        else:
            sig.append(f.name)
        body.append(f"    _set{i}(self, {f.name})")
    # an InitVar is no field, but the dataclass's own __init__ takes it: refuse any such gap
    wanted = list(inspect.signature(cls.__init__).parameters)[1:]
    if wanted != [f.name for f in fields]:
        raise TypeError(f"fast_init: {cls.__name__}.__init__ takes more than its fields "
                        f"(an InitVar?): expected {[f.name for f in fields]}, found {wanted}")
    src = f"def __init__(self, {', '.join(sig)}):\n" + ("\n".join(body) or "    pass") + "\n"
    exec(src, names)  # code generated from the class's own field names
    init = names["__init__"]
    init.__qualname__ = f"{cls.__qualname__}.__init__"
    init.__module__ = cls.__module__
    init.__doc__ = cls.__init__.__doc__
    cls.__init__ = init  # type: ignore[method-assign]  # the dataclass's own, replaced
    return cls
