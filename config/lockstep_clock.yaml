# lockstep_clock (ceva_ros.ros.lockstep)
# Generated from the ParamSpecs (ceva_ros.ros.params.params_yaml).
/**:
  ros__parameters:
    # sample time Ts of the graph (Table 1) [s], [1e-05, 1] s, read-only
    Ts: 0.001
    # number of distinct nodes that must acknowledge each step [1], [1, 1000], read-only
    expected_nodes: 1
    # first step k0 [1], [0, 4.61169e+18], read-only
    start_sample: 0
    # number of steps to run (0: until stopped) [1], [0, 4.61169e+18], read-only
    samples: 0
    # re-send the step if not every ack arrived in this wall time [s], [0.001, 600] s, read-only
    ack_timeout_s: 1.0
    # also publish /clock for use_sim_time [1], true or false, read-only
    publish_clock: true
