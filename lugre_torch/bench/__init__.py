"""The speed figures of ``scripts/benchmark.py`` (``benchmark``) and their parts: the exported step (``export``), the
recorded-data path (``recorded``), the sweep launchers (``sweep``). They time the experiments, so sit above them."""
