"""Onboard loop rates (paper, "Control Loop For Policy Rollout") and staleness bounds."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, kw_only=True)
class Rates:
    """Loop frequencies of the onboard stack; the sim step is one policy period."""

    lidar_hz: float = 5.0
    """Voxel-map update from the LiDAR."""
    odometry_hz: float = 18.0
    """Odometry pose and handle encoders."""
    camera_hz: float = 4.0
    """Camera, segmentation and detection."""
    policy_hz: float = 4.0
    """Policy inference (limited by the camera thread)."""
    control_hz: float = 10.0
    """Velocity commands to the robot, repeating the latest policy command."""

    @property
    def policy_period_s(self) -> float:
        return 1.0 / self.policy_hz


RATES = Rates()
"""Default rates; one simulator step lasts ``RATES.policy_period_s`` (0.25 s)."""


@dataclass(frozen=True, kw_only=True)
class StaleBounds:
    """How old the newest message of each stream may be before the runtime stops the robot.

    Each bound is a few periods of its stream, so one late or lost message is tolerated and two or
    three are not. The perception pipeline uses the same bounds to mark its BEV degraded.
    """

    lidar_s: float = 0.5
    """2.5 periods at 5 Hz."""
    odometry_s: float = 0.25
    """4.5 periods at 18 Hz."""
    camera_s: float = 0.75
    """3 periods at 4 Hz."""
    handle_s: float = 0.25
    """4.5 periods at 18 Hz."""
    command_s: float = 0.75
    """The control loop repeats the policy's last command for at most 3 policy periods."""

    def for_stream(self, stream: str) -> float:
        """The bound of ``stream`` (lidar, odometry, camera, handle, command)."""
        return getattr(self, f"{stream}_s")


STALE = StaleBounds()
"""Default staleness bounds."""
