"""The onboard BEV: the floor layer accumulated from camera masks (``floor``), painting through the
simulator's pixel rule (``paint``) and the fusion of every perception layer in paint order (``fusion``)."""
