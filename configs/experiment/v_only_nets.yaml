# @package _global_
# Ablation: nets of v alone (the paper's inputs), without |v|.
model:
  abs_input: false
