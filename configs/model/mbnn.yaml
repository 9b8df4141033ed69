# LuGre MBNN (section 3.2): theta_nn (n), varphi_nn (m), phi_nn (r) neurons.
hidden: 10            # n = m = r, as in the paper
hidden_theta: null    # override n
hidden_varphi: null   # override m
hidden_phi: null      # override r
c: 1.0                # activation constant of eq 41
v_scale: 0.05         # m/s, input scaling of every net
v_max: 0.1            # m/s, velocity range of the analytic initial fit
init: identified      # identified (fit eqs 14, 16, 17 for LuGre parameters re-identified on the training
                      # records) | analytic (for the nominal Table 1 parameters, the paper's) | random
learn_sigma1: true    # sigma_f of eq 24 trainable (starts at the nominal sigma1)
abs_input: true       # each net also sees |v| (|v_prev|): the coefficient functions have a kink at v = 0;
                      # false = the paper's nets of v alone
residual: true        # each net learns a correction to its analytic function for the init's parameters
                      # (kept as a prior); false = the paper's nets replace the functions (init=random needs false)
input_lead: 0.5       # samples: the nets see v_meas + input_lead (v_meas - v_meas_prev), a linear
                      # extrapolation against the alpha-beta filter's lag; 0 = the paper's (v_meas itself)
identify_plant: true  # init identified also re-identifies the nominal plant's J and B (the plant the cost
                      # runs through; the loop's controller keeps plant.nominal); false = plant.nominal's
