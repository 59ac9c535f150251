"""The pelvis push: the disturbance of ``synergait bench push`` and of the standing tuner's push parts.

A constant horizontal force on the pelvis for :data:`PUSH_S` through ``MjData.xfrc_applied`` -- a push
from outside the character, which its controller never applies -- and the rollout around it.
"""

from __future__ import annotations

import numpy as np

#: [s] how long the force acts (its impulse / PUSH_S is the force)
PUSH_S = 0.2
#: push directions in the walker's heading frame (forward, left)
DIRECTIONS = {"forward": (1.0, 0.0), "backward": (-1.0, 0.0), "left": (0.0, 1.0), "right": (0.0, -1.0)}


def push_rollout(walker, impulse: float, direction, before: float, after: float):
    """Roll one-character ``walker`` for ``before + PUSH_S + after`` s with an ``impulse`` [N s] push on its
    pelvis from ``before`` on, ``direction`` (forward, left) in its heading frame at the start. Returns the
    walker's :class:`~synergait.controllers.physics.RolloutResult`."""
    pel = walker.idx[0].body["pelvis"]
    ux, uy = direction
    c, s = np.cos(walker.yaw_cmd[0]), np.sin(walker.yaw_cmd[0])
    force = impulse / PUSH_S * np.array([c * ux - s * uy, s * ux + c * uy, 0.0])
    t0, t1 = before, before + PUSH_S

    def push(wk):  # the force for the ticks whose start lies in [t0, t1)
        wk.data.xfrc_applied[pel, :3] = force if t0 - 1e-9 <= wk.t < t1 - 1e-9 else 0.0

    return walker.run(before + PUSH_S + after, callback=push)
