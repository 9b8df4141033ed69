# optim=sgd (OptimConfig.preset("sgd")): the paper's eq 38, w <- w - eta dE/dw, the gradient by
# backprop-through-time (lugre_torch.learning.optim: the schema).
name: sgd
lr: 1.0e-6         # eta of eq 38
grad_clip: 1.0e3   # clip of the gradient norm: it guards the first steps
lm_lambda: null    # lm only
