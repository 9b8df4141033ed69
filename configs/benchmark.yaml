# python scripts/benchmark.py [device=cuda] [batch=64] [repeats=11] ...
# Figures (benchmark.json in the run directory): closed_loop_realtime_factor,
# closed_loop_realtime_factor_batch<batch>, train_step_speedup ('step' / 'scan'),
# train_samples_per_s; every one a ratio of the recorded median timings.
# The values are the schema's: lugre_torch.bench.benchmark.BenchmarkConfig.
defaults:
  - benchmark_schema
  - hydra/default  # configs/hydra/default.yaml: callbacks, run and sweep directories
  - plant: table1
  - sensors: paper
  - controller: paper
  - _self_
