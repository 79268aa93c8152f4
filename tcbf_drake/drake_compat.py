"""The pydrake calls whose form differs between the Drake versions tcbf-drake supports
(Drake 1.51 on Python 3.11, the newest Drake, 1.58 today, on Python 3.12 and 3.13): each is
written once, here, in a form that works on all of them.

* :func:`object_value`: an ``AbstractValue`` holding a Python object, for cache entries and
  abstract output ports that ``calc`` fills before anything reads them. ``Value[object](None)``
  and ``AbstractValue.Make(None)`` raise ``TypeError: object() takes no arguments`` on Drake
  1.58; ``Value[object]()`` works on 1.51 and 1.58 (it starts out holding a bare ``object()``).
* :func:`shared_value`: an ``AbstractValue`` holding a Python object that every context
  *shares*. pydrake's ``Value[object]`` deep-copies its object whenever a context is made or
  cloned (``copy.deepcopy``); a world's data (a formulation, a trajectory, a transferred
  barrier) is read-only in flight and may be large, so it is wrapped in a :class:`Shared`
  whose deep copy is itself.
"""

from __future__ import annotations

from pydrake.common.value import AbstractValue, Value


def object_value() -> AbstractValue:
    """A fresh ``Value[object]`` (module docstring); its initial content is not meaningful."""
    return Value[object]()


class Shared:
    """A read-only reference to ``value`` that ``copy.copy`` and ``copy.deepcopy`` return as
    it is (:func:`shared_value`)."""

    __slots__ = ("value",)

    def __init__(self, value):
        self.value = value

    def __copy__(self):
        return self

    def __deepcopy__(self, memo):
        return self


def shared_value(value) -> AbstractValue:
    """An ``AbstractValue`` holding :class:`Shared` ``(value)``: a context made from it, or a
    clone of that context, holds the same ``value`` object (module docstring). Read it with
    ``.get_value().value``."""
    return Value[object](Shared(value))
