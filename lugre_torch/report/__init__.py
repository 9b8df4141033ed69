"""Reports: Tables 2-5 beside the paper's numbers (``tables``, ``paper``), the figures of simulated runs (``plots``) and of
recorded logs (``plots_recorded``). Depends on physics and learning only."""
