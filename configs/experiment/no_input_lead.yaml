# @package _global_
# Ablation: the nets see the measured velocity itself (the paper's input), not v_meas advanced half a sample.
model:
  input_lead: 0.0
