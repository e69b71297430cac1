# open_detector / close_detector (Figure 11, eq 15); kind is set by the executable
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
    # full valve lift (Table 1) [m], (0, inf) m
    max_lift_m: 0.0071
    # open contact made when lift >= max_lift_m - open_threshold_m [m], (0, inf) m
    open_threshold_m: 0.0001
    # close contact made when lift <= close_threshold_m [m], (0, inf) m
    close_threshold_m: 5.0e-05
    # consecutive samples the contact condition must hold (1 = first sample) [1], [1, inf)
    debounce_samples: 1
