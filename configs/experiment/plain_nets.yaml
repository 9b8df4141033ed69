# @package _global_
# Plain nets (model.residual=false): each net replaces its coefficient function (the paper's architecture),
# fitted to the functions of the LuGre parameters identified on the training records.
model:
  residual: false
