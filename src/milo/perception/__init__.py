"""Onboard perception: LiDAR voxel map, walkable segmentation, detection, pedestrian depth and the handle,
each a small stage (``voxel``, ``segmentation``, ``detection``, ``objects``, ``depth``, ``handle``),
assembled by ``pipeline`` into the BEV that ``milo.bev`` paints; ``evaluate`` scores it against the
simulator on a scenario's synthetic sensors (``milo perceive``)."""
