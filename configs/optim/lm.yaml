# optim=lm (OptimConfig.preset("lm")): Levenberg-Marquardt on the residuals of eq 25, the Jacobian from
# forward-mode autograd (lugre_torch.learning.optim: the schema and why).
name: lm
lm_lambda: 1.0e-2  # the initial damping (then /3 after a successful step, x4 after a rejected one)
lr: null           # adam and sgd only
grad_clip: null    # adam and sgd only
