# optim=adam (OptimConfig.preset("adam")): Adam on the gradient of the cost by backprop-through-time
# (lugre_torch.learning.optim: the schema).
name: adam
lr: 1.0e-4         # learning rate
grad_clip: 0.0     # clip of the gradient norm (0: off)
lm_lambda: null    # lm only
