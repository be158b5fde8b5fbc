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


# Kinds of bad input and of impossible plans, one per answer a caller can act on (the
# node's PlanTour error codes map onto them one to one).
class InvalidGoalError(SceneError):
    """A goal that cannot be used at all: non-finite, beyond range, or in another frame.

    ``index`` is the goal's index in the list the caller gave (None if unknown)."""

    def __init__(self, message: str, index: int | None = None) -> None:
        super().__init__(message)
        self.index = index


class DuplicateGoalsError(SceneError):
    """Two goals coincide (a goal's index is its identity, so they are not merged)."""


class GoalInObstacleError(SceneError):
    """A goal lies inside an obstacle (grown by robot_radius)."""


class InvalidStartError(SceneError):
    """The start is non-finite, beyond range, in another frame or inside an obstacle."""


class UnreachableError(PlanningError):
    """Some goals (or the start) cannot reach the others on any collision-free path."""
