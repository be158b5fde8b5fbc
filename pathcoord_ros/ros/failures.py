"""Saving the scene of a plan that failed the independent fcl check (a planner bug).

The node never publishes such a tour; it answers PLANNER_BUG and writes the snapshot's
obstacles, goals, start, robot radius, frame and parameters as a scene YAML file into
the parameter ``failure_dir``, so that ``pathcoord plan FILE`` replays it and
``test/data/failures/`` can turn it into a regression test.
"""

from __future__ import annotations

import itertools
import os
from datetime import datetime
from typing import Any

import numpy as np

from ..core.world.scene import save_scene, scene_from_parts

_COUNTER = itertools.count(1)


def save_failure(folder: str, snap: Any, goals: np.ndarray | None, start: np.ndarray | None,
                 what: str, why: str, logger: Any) -> str:
    """Save the failing scene under ``folder``; returns the text to append to the answer
    (where it went, or why it was not saved). Never raises."""
    if snap is None or goals is None:
        return ""
    if not folder:
        return " (failure_dir is empty: scene not saved)"
    try:
        scene = scene_from_parts(frame_id=snap.params["frame_id"], robot_radius=snap.params["robot_radius"],
                                 obstacles=list(snap.obstacles), goals=goals, start=start, meshes=snap.meshes)
        stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
        path = os.path.join(os.path.expanduser(folder), f"{what}_{stamp}_{os.getpid()}_{next(_COUNTER)}.yaml")
        save_scene(scene, path, params=dict(snap.params),
                   comment=f"Saved by the path_coordinator node: {what} failed the independent fcl "
                           f"check (a planner bug).\n{why}\nReplay: pathcoord plan THIS_FILE")
    except Exception as e:  # noqa: BLE001 - saving is best effort; the answer goes out anyway
        logger.error(f"could not save the failing scene: {type(e).__name__}: {e}")
        return f" (the scene could not be saved: {e})"
    logger.error(f"{what}: the failing scene is saved in {path}")
    return f"; scene saved in {path}"
