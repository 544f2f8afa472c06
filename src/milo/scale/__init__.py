"""Scale out: evaluation episodes as Ray tasks and training sweeps with Ray Tune (the ``[scale]`` extra).

``executor`` runs independent pieces of work here or on Ray; ``sweep`` is ``milo sweep``. Ray is
imported only when one of them is asked for (docs/scale.md).
"""
