"""The 37 named observation channels of the Laikago environment (docs/design.md).

Order matters: it is the column order of the raw observation, of the replay ``.npz``
``obs`` array and of every layout and selection that names channels.
"""

from __future__ import annotations

LEGS: tuple[str, ...] = ("FR", "FL", "RR", "RL")
"""Leg order of the Laikago URDF: front-right, front-left, rear-right, rear-left."""

JOINTS: tuple[str, ...] = ("abd", "hip", "knee")
"""Joint order within a leg: abduction, hip, knee."""

JOINT_NAMES: tuple[str, ...] = tuple(f"{leg}_{joint}" for leg in LEGS for joint in JOINTS)

CHANNEL_NAMES: tuple[str, ...] = (
    ("base_x", "base_y", "base_z")
    + ("roll", "pitch", "yaw", "roll_rate", "pitch_rate", "yaw_rate")
    + tuple(f"q_{j}" for j in JOINT_NAMES)
    + tuple(f"dq_{j}" for j in JOINT_NAMES)
    + tuple(f"contact_{leg}" for leg in LEGS)
)
"""Names of the 37 raw observation channels, in observation order."""

N_CHANNELS: int = len(CHANNEL_NAMES)
assert N_CHANNELS == 37
