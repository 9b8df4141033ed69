# @package _global_
# The paper's MBNN as written (section 3.2): nets of v alone that replace the coefficient functions,
# initialized on Table 1's analytic functions, the measured velocity as it is, Table 1's J and B in the
# nominal plant. python scripts/train.py region=start experiment=paper_literal
model:
  residual: false
  abs_input: false
  init: analytic
  input_lead: 0.0
  identify_plant: false
