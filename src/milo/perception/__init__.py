"""Onboard perception: LiDAR voxel map, walkable segmentation, detection, pedestrian depth and the handle,
each a small stage (``voxel``, ``segmentation``, ``detection``, ``objects``, ``depth``, ``handle``), the
floor layer from the camera's masks (``floor``) and their fusion into the policy's BEV (``fusion``,
painted through ``milo.bev``), assembled by ``pipeline``. ``milo.eval.perception`` scores it against the
simulator on a scenario's synthetic sensors (``milo perceive``)."""
