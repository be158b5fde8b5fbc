"""The typed answer of ``plan_tour`` and ``compute_tour``: error codes and result fields.

``pathcoord_interfaces/srv/PlanTour`` and ``action/ComputeTour`` share their answer
(the service's response = the action's result, same constants). This module maps every
failure to exactly one error code (:func:`error_code_of`) and fills the answer from a
:class:`~pathcoord_ros.core.coordinator.planner.PlanResult` (:func:`fill_success`,
:func:`fill_failure`), so that the service and the action answer alike.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any

from builtin_interfaces.msg import Duration, Time
from nav_msgs.msg import Path

from pathcoord_interfaces.srv import PlanTour

from ..core.base.errors import (
    BudgetExceeded,
    DuplicateGoalsError,
    GoalInObstacleError,
    InputError,
    InvalidGoalError,
    InvalidStartError,
    PlanCanceled,
    PlanningError,
    UnreachableError,
    VerificationError,
)
from .transforms import TransformUnavailable

_R = PlanTour.Response
NONE, UNKNOWN, NO_GOALS, INVALID_GOAL = _R.NONE, _R.UNKNOWN, _R.NO_GOALS, _R.INVALID_GOAL
DUPLICATE_GOALS, GOAL_IN_OBSTACLE, UNREACHABLE = _R.DUPLICATE_GOALS, _R.GOAL_IN_OBSTACLE, _R.UNREACHABLE
INVALID_START, TIMEOUT, BUSY, CANCELED, PLANNER_BUG = (_R.INVALID_START, _R.TIMEOUT, _R.BUSY, _R.CANCELED,
                                                      _R.PLANNER_BUG)
STALE_OBSTACLES, OBSTACLE_REJECTED, TF_ERROR = _R.STALE_OBSTACLES, _R.OBSTACLE_REJECTED, _R.TF_ERROR
INVALID_REQUEST, NOT_ACTIVE, SHUTTING_DOWN = _R.INVALID_REQUEST, _R.NOT_ACTIVE, _R.SHUTTING_DOWN

#: Code -> its constant's name (for logs and tests).
CODE_NAMES: dict[int, str] = {getattr(_R, n): n for n in (
    "NONE", "UNKNOWN", "NO_GOALS", "INVALID_GOAL", "DUPLICATE_GOALS", "GOAL_IN_OBSTACLE", "UNREACHABLE",
    "INVALID_START", "TIMEOUT", "BUSY", "CANCELED", "PLANNER_BUG", "STALE_OBSTACLES", "OBSTACLE_REJECTED",
    "TF_ERROR", "INVALID_REQUEST", "NOT_ACTIVE", "SHUTTING_DOWN")}


class NoGoalsError(InputError):
    """Nothing to plan: no goals in the request and none (usable) from the goals topic."""


class BusyError(PlanningError):
    """Another tour plan is running (one at a time across plan_tour and compute_tour)."""


class StaleObstaclesError(PlanningError):
    """No obstacle set as new as the request's ``min_obstacles_stamp`` arrived in time."""


class ObstacleRejectedError(InputError):
    """A marker of the current obstacle set was rejected (the plan would ignore it)."""


class InvalidRequestError(InputError):
    """A request field that is not a goal is unusable (e.g. a negative ``time_budget``)."""


class NodeStopped(PlanningError):
    """The node cannot plan now: ``code`` NOT_ACTIVE (lifecycle) or SHUTTING_DOWN."""

    def __init__(self, message: str, code: int) -> None:
        super().__init__(message)
        self.code = code


def error_code_of(e: BaseException) -> int:
    """The one PlanTour error code of a failure (most specific type first)."""
    if isinstance(e, NodeStopped):
        return e.code
    table: Sequence[tuple[type[BaseException], int]] = (
        (PlanCanceled, CANCELED),
        (BusyError, BUSY),
        (StaleObstaclesError, STALE_OBSTACLES),
        (ObstacleRejectedError, OBSTACLE_REJECTED),
        (TransformUnavailable, TF_ERROR),
        (InvalidRequestError, INVALID_REQUEST),
        (VerificationError, PLANNER_BUG),
        (BudgetExceeded, TIMEOUT),
        (NoGoalsError, NO_GOALS),
        (InvalidGoalError, INVALID_GOAL),
        (DuplicateGoalsError, DUPLICATE_GOALS),
        (GoalInObstacleError, GOAL_IN_OBSTACLE),
        (InvalidStartError, INVALID_START),
        (UnreachableError, UNREACHABLE),
    )
    for kind, code in table:
        if isinstance(e, kind):
            return code
    return UNKNOWN


def duration(seconds: float) -> Duration:
    """``builtin_interfaces/Duration`` of ``seconds`` (>= 0)."""
    ns = max(0, int(round(float(seconds) * 1e9)))
    return Duration(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def seconds(d: Duration | Time) -> float:
    """A ``builtin_interfaces/Duration`` (or Time) in seconds."""
    return float(d.sec) + 1e-9 * float(d.nanosec)


def fill_failure(out: Any, code: int, message: str, planning_time: float, warnings: Sequence[str] = (),
                 obstacles_stamp: Time | None = None) -> Any:
    """An answer that carries only the failure: code, message, time, the obstacles' stamp
    (when the plan got that far), warnings; no tour."""
    out.error_code = int(code)
    out.error_msg = message
    out.planning_time = duration(planning_time)
    if obstacles_stamp is not None:
        out.obstacles_stamp = obstacles_stamp
    out.warnings = [str(w) for w in warnings]
    out.details_json = json.dumps({"error": CODE_NAMES.get(int(code), str(code))})
    return out


def details(result: Any, snapshot_info: dict[str, Any], planning_time: float) -> dict[str, Any]:
    """``details_json``: timing per stage, the TSP's stages, pair statistics and the
    inputs planned (counts, start, frame)."""
    rj = result.to_json()
    return {
        "timing": rj["timing"],
        "planning_time_s": round(planning_time, 6),
        "tsp": rj.get("tsp"),
        "pairwise": rj.get("pairwise"),
        "legs_reused": int((rj.get("pairwise") or {}).get("reused", 0)),
        "legs_planned": int((rj.get("pairwise") or {}).get("planned", 0)),
        "verified": rj.get("verified"),
        "open": bool(rj.get("open", False)),
        "start": rj.get("start"),
        **snapshot_info,
    }


def fill_success(out: Any, result: Any, path: Path, planning_time: float, warnings: Sequence[str],
                 snapshot_info: dict[str, Any], obstacles_stamp: Time | None = None) -> Any:
    """A successful answer from a PlanResult and the Path published on ``tour``; the
    stamp of the obstacles it was planned among."""
    out.error_code = NONE
    out.error_msg = ""
    out.tour = path
    out.order = [int(i) for i in result.order]
    out.length = float(result.tour_length)
    out.leg_lengths = [float(x) for x in result.tour.leg_lengths]
    out.planning_time = duration(planning_time)
    out.budget_hit = bool(result.budget_hit)
    if obstacles_stamp is not None:
        out.obstacles_stamp = obstacles_stamp
    out.warnings = [str(w) for w in warnings]
    out.details_json = json.dumps(details(result, snapshot_info, planning_time))
    return out
