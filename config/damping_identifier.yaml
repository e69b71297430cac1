# damping_identifier (eqs 6-12)
# Generated from the ParamSpecs (ceva_ros.ros.params.params_yaml).
/**:
  ros__parameters:
    # group: sample time Ts (Table 1) [s], [1e-05, 1] s, read-only
    Ts: 0.001
    # group: lockstep (simulated time; a sample runs once every input of the previous one has arrived) instead of the wall clock [1], true or false, read-only
    lockstep: false
    # group: -1 holds the first sample until this is set at run time; 0 starts at once; t > 0 (real time) starts on the first sample at or after wall time t (s since the epoch), so that processes start on one sample [s], [-1, 1e+10] s
    start_at_s: 0.0
    # group, lockstep: the first sample k0 (-1: join a graph that runs already, at the sample its other groups wait for) [1], [-1, 4.61169e+18], read-only
    start_sample: 0
    # group: stop after this many samples (0: never) [1], [0, 4.61169e+18], read-only
    samples: 0
    # group, lockstep: a group without inputs from other processes runs at most this many samples ahead of its consumers [1], [1, 50], read-only
    lockstep_window: 8
    # group, lockstep: the group hosting the plant emulator publishes /clock (use_sim_time) [1], true or false, read-only
    publish_clock: true
    # group, real time: wait for a sample serving the executor until this long before it, then busy-wait (0: a plain Ts timer) [s], [0, 0.001] s, read-only
    spin_margin_s: 0.0003
    # group, real time: run up to this many samples late, back to back, before skipping them [1], [0, 100], read-only
    max_catch_up_samples: 5
    # group, real time: at sample k, wait up to this long for the cross-process inputs of k - 1 before running with what is there (0: sample the inputs at k * Ts, as the MicroAutoBox does) [s], [0, 0.0005] s, read-only
    input_wait_s: 0.0
    # group, real time: run sample k up to this long before k * Ts as soon as every cross-process input of k - 1 has arrived (sample k of a block depends only on its inputs of k - 1: the same values, computed ahead; its stamp stays k * Ts); 0: every sample at k * Ts [s], [0, 0.0009] s, read-only
    lead_s: 0.0008
    # group: the layout of the graph's process groups (a preset such as bench, or groups separated by ":" of blocks separated by ","); a group that sends two or more wires to the others sends them as one message per sample on its cable _cable/<its first block> and takes theirs from theirs (every group of the graph must give the same one); empty: no cables, every wire on its own topic [1], any text, read-only
    cable_layout: ''
    # real time: an input not refreshed for this long (wall time, and as many of the node's own ticks) is stale [s], (0, 10] s
    input_timeout_s: 0.02
    # a message stamped ahead of the receiver's clock by more than this is refused [s], [0, 10] s
    max_stamp_ahead_s: 0.01
    # period of /diagnostics (steady time) [s], [0.01, 60] s, read-only
    diagnostics_period_s: 1.0
    # a scenario file of injected faults (YAML: fault, start_s, duration_s, target, parameters; ceva_ros.core.faults.load_faults): the node applies what concerns it; empty: none [1], any text, read-only
    faults_file: ''
    # group: a directory the process group records its wires to by sample (what its nodes publish and take; the report and the bag of a run come from these records); empty: not recorded [1], any text, read-only
    sample_log_dir: ''
    # group: the sample log of a process group writes a chunk to its file every this many samples (fewer: a reader, such as a live view, sees the samples sooner, at about 50 us of the loop per chunk) [samples], [1, 100000] samples, read-only
    sample_log_flush_samples: 250
    # end the node's process (as on SIGINT) when the bench run it belongs to ends (bench/end, published by ceva-bench run and the harness); false: run on [1], true or false, read-only
    stop_at_run_end: true
    # a tick whose period exceeds Ts by more than this counts as late [s], [0, 1] s
    late_tick_margin_s: 0.001
    # a user's block class that takes this block's place: path/file.py:Class, package.module:Class or an entry point of ceva_ros.blocks (ceva_ros.core.plugins); empty: the block's own step [1], any text, read-only
    block_class: ''
    # nominal model mass m_n (eq 10), calibrated [kg], (0, inf) kg
    m_n: 0.01
    # nominal model stiffness k_n (eq 10), calibrated [N/m], (0, inf) N/m
    k_n: 850.0
    # nominal model spring preload F_pn (eq 1, F), calibrated [N], [0, inf) N
    f_pn: 0.0
    # nominal opening pulse force F_n (eqs 5, 13), calibrated [N], (0, inf) N
    f_n: 47.7
    # nominal closing force F_close_n, applied towards the seat while the command is off [N], [0, inf) N
    f_close_n: 49.1
    # pure delay command edge -> model input tau_n (Figure 6) [s], [0, 0.1] s
    tau_n: 0.0
    # full lift x_max (Table 1), upper stop of the model [m], (0, inf) m
    x_max: 0.0071
    # no adaptation below this lift (the snubber and the start of a stroke) [m], [0, inf) m
    snubber_zone: 0.0025
    # no adaptation above x_max - stop_margin (the end of a stroke) [m], [0, inf) m
    stop_margin: 0.001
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
    fault.wire_drop:
      # inject: messages of a wire lost (every consumer alike); target * = every wire [1], true or false
      enabled: false
      # fraction of the messages lost [1], (0, 1]
      rate: 0.01
      # comma-separated input wires (servo_command, laser_lift); empty = every one [1], any text
      wires: ''
    fault.wire_delay:
      # inject: messages of a wire delivered late; target * = every wire [1], true or false
      enabled: false
      # added delay (samples) [1], [1, 1000]
      samples: 2
      # comma-separated input wires (servo_command, laser_lift); empty = every one [1], any text
      wires: ''
    fault.wire_duplicate:
      # inject: messages of a wire delivered twice; target * = every wire [1], true or false
      enabled: false
      # fraction of the messages duplicated [1], (0, 1]
      rate: 1.0
      # comma-separated input wires (servo_command, laser_lift); empty = every one [1], any text
      wires: ''
