"""Data package: vehicle models (``vehicles/``) and scenarios (``scenarios/``).

Registered with Drake's ``PackageMap`` as ``package://tcbf_drake/`` by
:func:`tcbf_drake.resources.ConfigurePackageMap`.
"""
