"""The formulation registry: one place that maps a formulation's name (the scenario's
``filter.formulation``) to the factory that builds it.

    from tcbf_drake.safety.registry import register_formulation

    def make_mine(scenario, params, transfer):
        return MyFormulation(...)          # the formulation protocol of TcbfFilter

    register_formulation("mine", make_mine)

after which a scenario with ``filter: {formulation: mine}``, loaded in the process that
registered it, is validated, and :func:`~tcbf_drake.builder.MakeNavigationDiagram` and
:func:`~tcbf_drake.simulate.fly` build and fly it like the shipped ones. A
factory is called as ``factory(scenario, params, transfer)``: the :class:`~tcbf_drake.scenario.
Scenario`, its :class:`~tcbf_drake.quadrotor.params.QuadrotorParams` and the paper's
:class:`~tcbf_drake.core.transfer.TransferredBarrier` of the scenario's inflated spheres (the
witness block and the metrics' ``b2`` use it whatever the formulation). It returns a
formulation: an object with the members of :class:`tcbf_drake.safety.protocol.Formulation`
(the optional abilities' defaults in :class:`~tcbf_drake.safety.protocol.FormulationDefaults`),
which :class:`~tcbf_drake.safety.filter.TcbfFilter` checks when it is built. The test suite
flies a toy formulation defined only there (``tests/test_registry.py``).

The four shipped names are known here from the start, so that a scenario naming one is
validated before :mod:`tcbf_drake.factories` (which registers their factories; the builder
imports it) is imported.
Certification has its own registry (:func:`tcbf_drake.certify.register_certify_formulation`):
a formulation need not be certifiable to fly.
"""

from __future__ import annotations

import re
from collections.abc import Callable

#: The shipped formulations, in the order the CLI lists them.
BUILTIN_FORMULATIONS = ("paper", "acceleration", "backstep", "braking")

#: name -> factory (``None`` for a shipped name until :mod:`tcbf_drake.factories` registers it).
_FACTORIES: dict[str, Callable | None] = dict.fromkeys(BUILTIN_FORMULATIONS)

_NAME = re.compile(r"[a-z][a-z0-9_]{0,39}")


def register_formulation(name: str, factory: Callable, *, replace: bool = False) -> None:
    """Register ``factory(scenario, params, transfer) -> formulation`` under ``name``
    (lower-case letters, digits and ``_``, starting with a letter, at most 40 characters).

    Raises:
        TypeError: ``factory`` is not callable.
        ValueError: a malformed name, or a name that already has a factory (pass
            ``replace=True`` to replace it on purpose).
    """
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise ValueError(
            "register_formulation: the name must be lower-case letters, digits and '_', "
            f"starting with a letter, at most 40 characters; got {name!r}"
        )
    if not callable(factory):
        raise TypeError(
            f"register_formulation: factory must be callable (scenario, params, transfer) -> "
            f"formulation, got {type(factory).__name__}"
        )
    if _FACTORIES.get(name) is not None and not replace:
        raise ValueError(
            f"register_formulation: {name!r} is already registered; pass replace=True to replace it"
        )
    _FACTORIES[name] = factory


def formulation_names() -> tuple[str, ...]:
    """Every registered name: the shipped ones first, then the others in registration order."""
    return tuple(_FACTORIES)


def formulation_factory(name: str) -> Callable:
    """The factory registered under ``name``.

    Raises:
        ValueError: ``name`` is not registered (the message lists the registered names).
    """
    factory = _FACTORIES.get(name)
    if factory is None and name in _FACTORIES:
        raise ValueError(  # a shipped name before tcbf_drake.factories was imported
            f"formulation {name!r} has no factory yet: import tcbf_drake.factories (it "
            "registers the shipped formulations; tcbf_drake.builder imports it)"
        )
    if factory is None:
        raise ValueError(
            f"unknown formulation {name!r}; valid names are {list(formulation_names())}"
        )
    return factory
