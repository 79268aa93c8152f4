"""The pydrake calls whose form differs between the Drake versions tcbf-drake supports
(Drake 1.51 on Python 3.11, the newest Drake, 1.58 today, on Python 3.12 and 3.13): each is
written once, here, in a form that works on all of them.

* :func:`object_value`: an ``AbstractValue`` holding a Python object, for cache entries and
  abstract output ports that ``calc`` fills before anything reads them. ``Value[object](None)``
  and ``AbstractValue.Make(None)`` raise ``TypeError: object() takes no arguments`` on Drake
  1.58; ``Value[object]()`` works on 1.51 and 1.58 (it starts out holding a bare ``object()``).
"""

from __future__ import annotations

from pydrake.common.value import AbstractValue, Value


def object_value() -> AbstractValue:
    """A fresh ``Value[object]`` (module docstring); its initial content is not meaningful."""
    return Value[object]()
