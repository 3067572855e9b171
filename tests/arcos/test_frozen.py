"""arcos.frozen.fast_init: the faster __init__ keeps every dataclass behaviour."""

from __future__ import annotations

import dataclasses
from dataclasses import FrozenInstanceError, InitVar, dataclass, field

import pytest

from powerbot.arcos.codec import Packet
from powerbot.arcos.frozen import fast_init
from powerbot.arcos.packets import Sip
from powerbot.arcos.units import RobotState


@fast_init
@dataclass(frozen=True, slots=True)
class _Thing:
    a: int
    b: str = "b"
    c: dict[str, int] = field(default_factory=dict)


def test_positional_keyword_defaults_and_factories() -> None:
    t = _Thing(1)
    assert (t.a, t.b, t.c) == (1, "b", {})
    assert _Thing(2, "x", {"k": 1}) == _Thing(a=2, b="x", c={"k": 1})
    assert _Thing(1).c is not _Thing(1).c           # a fresh default per instance
    assert dataclasses.replace(t, b="y") == _Thing(1, "y")
    assert repr(t) == "_Thing(a=1, b='b', c={})"
    with pytest.raises(TypeError):
        _Thing()  # type: ignore[call-arg]  # the missing argument is the point
    with pytest.raises(TypeError):
        _Thing(1, "b", {}, 4)  # type: ignore[call-arg]  # one too many
    with pytest.raises(FrozenInstanceError):
        t.a = 5  # type: ignore[misc]  # frozen is the point


def test_refuses_what_it_cannot_reproduce() -> None:
    @dataclass(frozen=True, slots=True)
    class WithPost:
        a: int

        def __post_init__(self) -> None:
            pass

    @dataclass(slots=True)
    class Mutable:
        a: int

    @dataclass(frozen=True)
    class NoSlots:
        a: int

    @dataclass(frozen=True, slots=True)
    class WithInitVar:  # no __post_init__: the dataclass's __init__ takes b and drops it
        a: int
        b: InitVar[int] = 0

    for cls in (WithPost, Mutable, NoSlots, WithInitVar):
        with pytest.raises(TypeError):
            fast_init(cls)


@pytest.mark.parametrize("cls", [Sip, RobotState, Packet])
def test_hot_classes_store_every_field_in_its_own_slot(cls: type) -> None:
    names = [f.name for f in dataclasses.fields(cls)]
    values = [f"v{i}" for i in range(len(names))]
    obj = cls(*values)
    assert [getattr(obj, n) for n in names] == values
    assert cls(**dict(zip(names, values, strict=True))) == obj
    assert cls.__init__.__qualname__ == f"{cls.__qualname__}.__init__"
