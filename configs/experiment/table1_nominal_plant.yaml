# @package _global_
# Ablation: the cost runs through Table 1's J and B instead of J and B re-identified on the training records.
model:
  identify_plant: false
