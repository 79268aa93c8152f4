"""Every public module, class and function of the package documents itself."""

import importlib
import inspect
import pkgutil
import re

import tcbf_drake


def public_objects():
    for info in pkgutil.walk_packages(tcbf_drake.__path__, "tcbf_drake."):
        if info.name.startswith("tcbf_drake.models"):
            continue
        module = importlib.import_module(info.name)
        yield info.name, module
        for name, obj in vars(module).items():
            if name.startswith("_") or getattr(obj, "__module__", None) != module.__name__:
                continue
            if inspect.isclass(obj) or inspect.isfunction(obj):
                yield f"{info.name}.{name}", obj


def test_every_public_object_has_a_docstring():
    missing = [name for name, obj in public_objects() if not (obj.__doc__ or "").strip()]
    assert not missing, f"undocumented: {missing}"


def _args_section(doc: str):
    """The text of a Google-style ``Args:`` section, or ``None``."""
    m = re.search(
        r"\n\s*Args:\n(.*?)(?=\n\s*\n|\n\s*(?:Returns|Raises|Yields|Attributes|Example)s?:|\Z)",
        doc,
        flags=re.S,
    )
    return m.group(1) if m else None


def _documented_callables():
    for name, obj in public_objects():
        if inspect.isfunction(obj):
            yield name, obj, obj.__doc__ or ""
        elif inspect.isclass(obj) and "__init__" in vars(obj):
            yield name, obj.__init__, obj.__doc__ or ""


def _missing_arguments(func, section: str) -> list[str]:
    sig = inspect.signature(func)
    names = [
        p
        for p, v in sig.parameters.items()
        if p not in ("self", "cls") and v.kind not in (v.VAR_POSITIONAL, v.VAR_KEYWORD)
    ]
    return [p for p in names if not re.search(rf"\b{re.escape(p)}\b", section)]


def test_an_args_section_documents_every_argument():
    """Where a docstring has an ``Args:`` section, it names every parameter."""
    problems = []
    for name, func, doc in _documented_callables():
        section = _args_section(doc)
        if section is not None:
            missing = _missing_arguments(func, section)
            if missing:
                problems.append(f"{name}: {missing}")
    assert not problems, "Args sections missing parameters:\n" + "\n".join(problems)


#: The entry points a user calls first: each documents its arguments in an ``Args:`` section.
ENTRY_POINTS = (
    "tcbf_drake.builder.MakeNavigationDiagram",
    "tcbf_drake.simulate.simulate",
    "tcbf_drake.simulate.fly",
    "tcbf_drake.simulate.fly_both",
    "tcbf_drake.live.LiveSession",
    "tcbf_drake.safety.filter.TcbfFilter",
)


def test_entry_points_have_an_args_section():
    objects = dict(public_objects())
    for name in ENTRY_POINTS:
        doc = objects[name].__doc__ or ""
        assert _args_section(doc) is not None, f"{name}: no Args: section"


def test_the_args_check_catches_a_missing_argument():
    def documented(a, b):
        """Do it.

        Args:
            a: the first.
        """

    assert _missing_arguments(documented, _args_section(documented.__doc__)) == ["b"]
