# open_detector / close_detector (Figure 11, eq 15); kind is set by the executable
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
    # full valve lift (Table 1) [m], (0, inf) m
    max_lift_m: 0.0071
    # open contact made when lift >= max_lift_m - open_threshold_m [m], (0, inf) m
    open_threshold_m: 0.0001
    # close contact made when lift <= close_threshold_m [m], (0, inf) m
    close_threshold_m: 5.0e-05
    # consecutive samples the contact condition must hold (1 = first sample) [1], [1, inf)
    debounce_samples: 1
    fault.detector_stuck_closed:
      # inject: the contact switch stays closed: the detector reports its contact every sample [1], true or false
      enabled: false
    fault.detector_stuck_open:
      # inject: the contact switch stays open: the detector never reports its contact [1], true or false
      enabled: false
    fault.detector_missed:
      # inject: contact make edges missed: the contact stays open until the valve leaves [1], true or false
      enabled: false
      # fraction of the make edges missed [1], (0, 1]
      rate: 0.5
    fault.detector_chatter:
      # inject: contact bounce at every make and break edge [1], true or false
      enabled: false
      # bounces per edge [1], [1, 100]
      count: 3
      # duration of each open and closed phase of a bounce (whole samples, at least one) [s], (0, 0.1] s
      bounce_s: 0.001
    fault.detector_delay:
      # inject: the contact reported late [1], true or false
      enabled: false
      # added delay of the contact (samples) [1], [1, 1000]
      samples: 3
    fault.wire_drop:
      # inject: messages of a wire lost (every consumer alike); target * = every wire [1], true or false
      enabled: false
      # fraction of the messages lost [1], (0, 1]
      rate: 0.01
      # comma-separated input wires (servo_command, valve_state); empty = every one [1], any text
      wires: ''
    fault.wire_delay:
      # inject: messages of a wire delivered late; target * = every wire [1], true or false
      enabled: false
      # added delay (samples) [1], [1, 1000]
      samples: 2
      # comma-separated input wires (servo_command, valve_state); empty = every one [1], any text
      wires: ''
    fault.wire_duplicate:
      # inject: messages of a wire delivered twice; target * = every wire [1], true or false
      enabled: false
      # fraction of the messages duplicated [1], (0, 1]
      rate: 1.0
      # comma-separated input wires (servo_command, valve_state); empty = every one [1], any text
      wires: ''
