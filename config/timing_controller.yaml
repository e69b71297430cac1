# timing_controller (eqs 13-15, Table 2)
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
    # controller mode [1], one of open-loop, paper-identified, paper-sensorless, improved
    mode: 'paper-sensorless'
    # servo command voltage when on (section 4.2) [V], (0, inf) V
    max_voltage_v: 12.0
    # ECU preview L (must exceed every advance in samples; the ECU's lead_samples) [1], [1, inf)
    lead_samples: 20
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
    # largest advance of the improved mode (the ECU's max_advance_s) [s], [0, inf) s
    improved_max_advance_s: 0.019
    # largest retard of the improved mode [s], [0, inf) s
    improved_max_retard_s: 0.012
    # integral gain of the improved mode (per cycle) [1], (0, 1]
    improved_gain: 0.5
    # above this engine speed the paper modes hold K at 0 (sec 3.2) [rpm], (0, inf) rpm
    rpm_limit: 1000.0
    # known latency of the detection chain, subtracted from each elapsed time [s], (-inf, inf) s
    elapsed_bias_s: 0.0
    # when an input the mode needs (the detectors: paper-sensorless, improved; the identifier: paper-identified) is lost or flagged faulty: hold the last K and advances, or the open-loop schedule (K = 0) [1], one of hold, open-loop
    fallback: 'hold'
    fault.wire_drop:
      # inject: messages of a wire lost (every consumer alike); target * = every wire [1], true or false
      enabled: false
      # fraction of the messages lost [1], (0, 1]
      rate: 0.01
      # comma-separated input wires (ecu_desired, laser_lift, open_detector_state, close_detector_state, b_hat); empty = every one [1], any text
      wires: ''
    fault.wire_delay:
      # inject: messages of a wire delivered late; target * = every wire [1], true or false
      enabled: false
      # added delay (samples) [1], [1, 1000]
      samples: 2
      # comma-separated input wires (ecu_desired, laser_lift, open_detector_state, close_detector_state, b_hat); empty = every one [1], any text
      wires: ''
    fault.wire_duplicate:
      # inject: messages of a wire delivered twice; target * = every wire [1], true or false
      enabled: false
      # fraction of the messages duplicated [1], (0, 1]
      rate: 1.0
      # comma-separated input wires (ecu_desired, laser_lift, open_detector_state, close_detector_state, b_hat); empty = every one [1], any text
      wires: ''
