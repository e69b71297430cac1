# ecu_timing_generator (eq 13)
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
    # engine speed (default; update() may override it) [rpm], (0, inf) rpm
    rpm: 1000.0
    # desired valve-open command crank angle in the cycle [deg], [0, 720) deg
    open_deg: 0.0
    # desired valve-close command crank angle in the cycle [deg], [0, 720) deg
    close_deg: 240.0
    # opening time of the 40 degC open-loop valve as the open detector measures it (Delta t_desired, eq 15; Table 1 says 6 ms to full lift) [s], [0, inf) s
    ref_opening_time_s: 0.007
    # closing time of the 40 degC open-loop valve as the close detector measures it (Delta t_desired, eq 15; Table 1 says 5 ms to the seat) [s], [0, inf) s
    ref_closing_time_s: 0.006
    # preview L: the output at k is the command at k + L [1], [1, inf)
    lead_samples: 16
    # largest command advance a controller may apply; L Ts must exceed it [s], [0, inf) s
    max_advance_s: 0.012
    # start of the first cycle (the valve rests closed before it) [s], [0, inf) s
    start_offset_s: 0.02
