"""The project's own error types.

Every failure a user can cause (a bad scene, a bad marker, a bad parameter, an
impossible request) is raised as one of these, with a message that names the culprit.
Anything else escaping the core is a bug.
"""

from __future__ import annotations


class PathcoordError(Exception):
    """Base class of all errors the planning core raises on purpose."""


class InputError(PathcoordError, ValueError):
    """Bad input: a scene, a shape, a goal or a parameter that cannot be used.

    The command line exits with status 2 on it; the node rejects the culprit and keeps
    the rest.
    """


class SceneError(InputError):
    """A scene file or scene dictionary that is malformed or geometrically invalid."""


class ShapeError(InputError):
    """A degenerate or non-finite obstacle shape (flat, collinear, NaN, ...)."""


class ParameterError(InputError):
    """A parameter name that does not exist, or a value of the wrong type or range."""


class PlanningError(PathcoordError, RuntimeError):
    """Planning could not produce an answer (unreachable goals, internal check failed)."""


class BudgetExceeded(PlanningError):
    """The planning time budget ran out before a plan was complete."""


class VerificationError(PlanningError):
    """A planned path failed the independent (python-fcl) collision check: a bug."""


class PlanCanceled(PlanningError):
    """The caller canceled the plan (raised from its progress callback)."""
