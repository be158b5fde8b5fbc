"""core/warmup.py: one call loads every compiled kernel a plan uses (in a fresh process)."""

from __future__ import annotations

import json
import subprocess
import sys

from common import REPO, SCENES

# In a fresh interpreter: load the kernels, then plan two scenes (a dense tour and a
# two-goal leg) and count the compiled signatures every numba dispatcher of the core gained
# during the plans: a kernel that load_kernels missed would be loaded (or compiled) there.
_CHILD = r"""
import json, sys
from numba.core.registry import CPUDispatcher
import pathcoord_ros.core as core_pkg
from pathcoord_ros.core.coordinator.warmup import load_kernels
first = load_kernels()
second = load_kernels()
from pathcoord_ros.core.base.params import Params
from pathcoord_ros.core.coordinator.planner import plan
from pathcoord_ros.core.world.scene import load_scene, scene_from_parts

def dispatchers():
    out = {}
    for name, mod in list(sys.modules.items()):
        if not name.startswith("pathcoord_ros.core."):
            continue
        for attr, obj in vars(mod).items():
            if isinstance(obj, CPUDispatcher):
                out[f"{name}.{attr}"] = len(obj.signatures)
    return out

before = dispatchers()
sc = load_scene(sys.argv[1])
plan(sc, Params())
two = scene_from_parts(sc.frame_id, sc.robot_radius, sc.obstacles, sc.goals[:2])
plan(two, Params())
after = dispatchers()
gained = {k: after[k] - before.get(k, 0) for k in after if after[k] != before.get(k, 0)}
print(json.dumps({"first": first, "second": second, "gained": gained, "n": len(after)}))
"""


def test_load_kernels_covers_a_plan():
    proc = subprocess.run([sys.executable, "-c", _CHILD, str(SCENES / "dense_shelves.yaml")],
                          capture_output=True, text=True, timeout=600, cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["first"] > 0.0
    assert out["second"] == 0.0          # once per process
    assert out["n"] >= 10                # the core's kernels were found at all
    assert out["gained"] == {}, f"kernels loaded only by the plan: {out['gained']}"
