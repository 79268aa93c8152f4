"""Every public module, class and function of the package documents itself."""

import importlib
import inspect
import pkgutil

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
