"""Scale out: independent pieces of work (evaluation episodes, validations) here or as Ray tasks
(``executor``, the ``[scale]`` extra), below ``milo.eval`` and ``milo.learn``, which fan their jobs out
on it. Training sweeps on Ray Tune are ``milo.learn.sweep`` (``milo sweep``, ``milo.sweep``). Ray is
imported only when asked for (docs/scale.md).
"""
