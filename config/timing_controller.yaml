# timing_controller (eqs 13-15, Table 2)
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
    # controller mode [1], one of open-loop, paper-identified, paper-sensorless, improved
    mode: 'paper-sensorless'
    # servo command voltage when on (section 4.2) [V], (0, inf) V
    max_voltage_v: 12.0
    # ECU preview L (must exceed every advance in samples) [1], [1, inf)
    lead_samples: 16
    # largest timing compensation factor K (eq 14) [1], [0, inf)
    k_max: 3
    # largest advance (K Ts)max of the paper modes (eq 14) [s], [0, inf) s
    kts_max_s: 0.006
    # advance of one step of K (the T_s of eq 14); Ts gives eq 14 literally, see docs/calibration.md [s], (0, inf) s
    advance_per_k_s: 0.002
    # Table 2 b_hat column: desired value, K=1, K=2, ..., limit [N s/m], [0, inf) N s/m
    b_table: [40.0, 60.0, 80.0, 100.0]
    # Table 2 E_timing column (lateness -E_timing): desired value, K=1, ..., limit [s], [0, inf) s
    e_table_s: [0.0, 0.001, 0.003, 0.005]
    # hysteresis of the b_hat mapping [N s/m], [0, inf) N s/m
    b_hysteresis: 2.0
    # hysteresis of the E_timing mapping [s], [0, inf) s
    e_hysteresis_s: 0.0005
    # consecutive updates a new K must be asked for before it is taken [1], [1, inf)
    confirm_cycles: 1
    # how paper-sensorless combines opening and closing lateness [1], one of mean, max, open, close
    sensorless_combine: 'mean'
    # largest advance of the improved mode [s], [0, inf) s
    improved_max_advance_s: 0.012
    # largest retard of the improved mode [s], [0, inf) s
    improved_max_retard_s: 0.012
    # integral gain of the improved mode (per cycle) [1], (0, 1]
    improved_gain: 0.5
    # above this engine speed K is held at 0 (sec 3.2) [rpm], (0, inf) rpm
    rpm_limit: 1000.0
    # known latency of the detection chain, subtracted from each elapsed time [s], (-inf, inf) s
    elapsed_bias_s: 0.0
