"""Frames other than the node's ``frame_id``: looked up with tf2 when ``tf2_ros`` is there.

A robot's ROS install has ``tf2_ros``; the node then keeps a ``tf2_ros.Buffer`` fed by a
``TransformListener`` and transforms markers, goals and the start given in another frame
into ``frame_id``. Without ``tf2_ros`` (a venv of PyPI wheels: tf2 has none) nothing
can be transformed and data in another frame is refused naming its frame. A test or a
caller with its own transforms injects any object with tf2's ``lookup_transform(target,
source, time, timeout)`` (a ``tf2_ros.Buffer`` or a fake).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from builtin_interfaces.msg import Time

from ..core.base.errors import InputError
from .conversions import normalize_frame, quaternion_to_matrix

#: A rigid transform ``(R, t)``: ``p_target = R @ p_source + t``.
RigidTransform = tuple[np.ndarray, np.ndarray]


class TransformUnavailable(InputError):
    """No transform from a frame to the node's ``frame_id`` (tf2 missing, or no such link)."""

    def __init__(self, message: str, frame: str) -> None:
        super().__init__(message)
        self.frame = frame


def tf2_buffer(node: Any) -> tuple[Any, Any] | None:
    """A ``tf2_ros.Buffer`` and the ``TransformListener`` that feeds it from ``node``'s
    ``/tf`` and ``/tf_static`` subscriptions; None when ``tf2_ros`` is not importable."""
    try:
        import tf2_ros
    except ImportError:
        return None
    buffer = tf2_ros.Buffer()
    return buffer, tf2_ros.TransformListener(buffer, node, spin_thread=False)


class FrameTransformer:
    """Transforms into ``target`` (the node's frame) through a tf2-style ``buffer``.

    ``buffer`` None: no transforms at all (every other frame is refused, naming it)."""

    def __init__(self, target: str, buffer: Any = None, listener: Any = None) -> None:
        self.target = normalize_frame(target)
        self.buffer = buffer
        self.listener = listener  # kept alive with the buffer it feeds

    @property
    def available(self) -> bool:
        """True when frames can be looked up at all (tf2_ros or an injected buffer)."""
        return self.buffer is not None

    def lookup(self, frame: str, stamp: Time | None = None) -> RigidTransform:
        """``(R, t)`` taking points of ``frame`` into the target frame at ``stamp`` (None or
        zero: the latest transform). Raises :class:`TransformUnavailable` naming the frame."""
        source = normalize_frame(frame)
        if source == self.target:
            return np.eye(3), np.zeros(3)
        if self.buffer is None:
            raise TransformUnavailable(
                f"frame {frame!r} is not the node's frame_id {self.target!r} and tf2_ros is not "
                f"installed, so no transform from {frame!r} can be looked up", frame)
        import rclpy.duration
        import rclpy.time

        when = rclpy.time.Time() if stamp is None else rclpy.time.Time.from_msg(stamp)
        try:
            ts = self.buffer.lookup_transform(self.target, source, when, rclpy.duration.Duration())
        except Exception as e:  # noqa: BLE001 - tf2's Lookup/Connectivity/Extrapolation errors and more
            raise TransformUnavailable(f"no transform from frame {frame!r} to {self.target!r} "
                                       f"({type(e).__name__}: {e})", frame) from None
        tr = ts.transform
        t = np.array([tr.translation.x, tr.translation.y, tr.translation.z], dtype=np.float64)
        if not np.all(np.isfinite(t)):
            raise TransformUnavailable(f"the transform from {frame!r} to {self.target!r} is not finite", frame)
        return quaternion_to_matrix(tr.rotation, f"the transform from {frame!r}"), t

    def points(self, frame: str, points: np.ndarray, stamp: Time | None = None) -> np.ndarray:
        """``points`` (k, 3) given in ``frame``, in the target frame."""
        R, t = self.lookup(frame, stamp)
        return np.asarray(points, dtype=np.float64).reshape(-1, 3) @ R.T + t
