# python scripts/summarize.py DIR : sweep.csv, sweep.md, cost_vs_neurons.png, table_cells.png of a multirun dir
dir: ""        # the multirun (or run) directory of train.py, reproduce.py or compensate.py jobs (or: DIR as the first argument)
plots: true

hydra:
  run:
    dir: outputs/summarize/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
