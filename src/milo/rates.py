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
