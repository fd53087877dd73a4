"""Episode-level strategies, one small explicit registry (LeRobot style), and
users' policies by import path (``package.module:Class``)."""

from __future__ import annotations

import importlib
import os
import sys

from policies.approach import VisionApproachPolicy
from policies.base import EpisodeContext, Policy, PolicyOutcome
from policies.bounds import BlindPolicy, OraclePolicy
from policies.force import SpiralPolicy, VisionForcePolicy, WristForcePolicy
from policies.vision import VisionOnlyPolicy
from vfi.errors import InputError

POLICIES: dict[str, type] = {"oracle": OraclePolicy, "blind": BlindPolicy, "vision-only": VisionOnlyPolicy,
                             "vision-approach": VisionApproachPolicy, "vision-force": VisionForcePolicy,
                             "wrist-force": WristForcePolicy, "spiral": SpiralPolicy}


def policy_class(spec: str, option: str = "--policy") -> type[Policy]:
    """The class ``spec`` names, a :class:`~policies.base.Policy`: a registered
    name, or ``package.module:Class`` (importable: installed, on PYTHONPATH,
    or under the working directory). An InputError naming ``option`` if it
    names none, or if the class's declarations are not of their kinds."""
    if ":" not in spec:
        if spec in POLICIES:
            return POLICIES[spec]
        raise InputError(f"{option}: unknown policy {spec!r}; known policies: {', '.join(sorted(POLICIES))}, "
                         "or package.module:Class for your own")
    module, _, name = spec.partition(":")
    if not module or not name:
        raise InputError(f"{option} {spec!r}: give package.module:Class")
    # As `python -m` would, so that a policy module beside the user's files
    # imports; appended, so that it never shadows an installed package.
    if os.getcwd() not in sys.path:
        sys.path.append(os.getcwd())
    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as e:
        # Only the module named is bad input; a module it imports that is
        # missing is the policy's own failure (a traceback).
        if e.name is None or not (module == e.name or module.startswith(e.name + ".")):
            raise
        raise InputError(f"{option} {spec!r}: no module named {e.name!r} (it must be importable: installed, "
                         "on PYTHONPATH, or under the working directory)") from None
    cls = getattr(mod, name, None)
    if not isinstance(cls, type) or not callable(getattr(cls, "run", None)):
        raise InputError(f"{option} {spec!r}: {module} has no policy class {name!r} (a class with a run(ctx) method)")
    if issubclass(cls, Policy):
        return cls
    # A class of its own: given the base's defaults for what it does not
    # declare, and its declarations checked as a subclass's are.
    try:
        return type(cls.__name__, (cls, Policy), {"__module__": cls.__module__})
    except TypeError as e:
        raise InputError(f"{option} {spec!r}: {e}") from None


def make_policy(name: str) -> Policy:
    """A fresh policy of the class ``name`` names (:func:`policy_class`)."""
    return policy_class(name)()


__all__ = ["POLICIES", "EpisodeContext", "Policy", "PolicyOutcome", "make_policy", "policy_class"]
