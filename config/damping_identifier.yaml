# damping_identifier (eqs 6-12)
# Generated from the ParamSpecs (ceva_ros.ros.params.params_yaml).
/**:
  ros__parameters:
    # sample time Ts of the node (Table 1) [s], [1e-05, 1] s, read-only
    Ts: 0.001
    # lockstep mode: steps come from /lockstep/step under use_sim_time instead of a wall-clock timer [1], true or false, read-only
    lockstep: false
    # real time: an input not refreshed for this long (wall time, and as many of the node's own ticks) is stale [s], (0, 10] s
    input_timeout_s: 0.02
    # period of /diagnostics (steady time) [s], [0.01, 60] s, read-only
    diagnostics_period_s: 1.0
    # a tick whose period exceeds Ts by more than this counts as late [s], [0, 1] s
    late_tick_margin_s: 0.001
    # nominal model mass m_n (eq 10), calibrated [kg], (0, inf) kg
    m_n: 0.01
    # nominal model stiffness k_n (eq 10), calibrated [N/m], (0, inf) N/m
    k_n: 1000.0
    # nominal model spring preload F_pn (eq 1, F), calibrated [N], [0, inf) N
    f_pn: 0.0
    # nominal opening pulse force F_n (eqs 5, 13), calibrated [N], (0, inf) N
    f_n: 40.0
    # nominal closing force F_close_n, applied towards the seat while the command is off [N], [0, inf) N
    f_close_n: 48.5
    # pure delay command edge -> model input tau_n (Figure 6) [s], [0, 0.1] s
    tau_n: 0.0
    # full lift x_max (Table 1), upper stop of the model [m], (0, inf) m
    x_max: 0.0071
    # no adaptation below this lift (snubber) [m], [0, inf) m
    snubber_zone: 0.001
    # no adaptation above x_max - stop_margin [m], [0, inf) m
    stop_margin: 0.0002
    # adaptation allowed within this time after an edge [s], (0, inf) s
    adapt_window: 0.025
    # normalised adaptation gain alpha (eq 7), 0 < alpha < 2 [1], (0, 2)
    alpha: 0.2
    # normaliser floor s_floor of the gradient, eps = s_floor^2 [m/(N s/m)], (0, inf) m/(N s/m)
    sensitivity_floor: 1.0e-06
    # largest |b_hat| change in one sample [N s/m], (0, inf) N s/m
    max_step: 25.0
    # lower bound of b_hat [N s/m], (0, inf) N s/m
    b_min: 5.0
    # upper bound of b_hat [N s/m], (0, inf) N s/m
    b_max: 300.0
    # initial b_hat [N s/m], (0, inf) N s/m
    b_init: 40.0
