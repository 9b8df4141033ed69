"""What the scripts call around an experiment: the config store (``store``: the schemas in Hydra's ConfigStore), the
run-directory guards and the one-line errors (``config``), the sweep callbacks (``sweep``), the allocator setting
(``memory``). Above everything else in the package: only scripts and tests import it."""
