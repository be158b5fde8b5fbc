"""Test-session settings: the mesh-piece cache (core/mesh.py) goes to a temporary
directory, never into the user's own cache."""

from __future__ import annotations

import os
import tempfile

os.environ["XDG_CACHE_HOME"] = tempfile.mkdtemp(prefix="pathcoord-test-cache-")
