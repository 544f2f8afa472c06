"""The BEV's drawing library, below both the simulator and the onboard perception: the primitives
(``draw``) the simulator's renderer and the fusion share, so a shape covers the same pixels in both,
and painting odom-frame shapes into a robot's BEV (``paint``). What is painted, and the fusion of
the perception layers, is ``milo.perception`` (``floor``, ``fusion``, ``pipeline``)."""
