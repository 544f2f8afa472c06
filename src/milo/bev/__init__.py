"""The BEV: drawing primitives shared with the simulator (``draw``), the floor layer accumulated
from camera masks (``floor``), painting odom-frame shapes (``paint``) and the fusion of every
perception layer in paint order (``fusion``)."""
