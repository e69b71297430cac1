# plant_emulator: CEVA plant (eqs 1-5) and laser sensor (Table 1)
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
    # oil temperature (settable at run time: cold start) [degC], [-20, 100] degC
    oil_temp_c: 40.0
    # cold start: the oil warms linearly from oil_temp_c to this over oil_ramp_s (from the first sample) [degC], [-20, 100] degC, read-only
    oil_ramp_to_c: 40.0
    # duration of the cold-start ramp (0 = no ramp) [s], [0, 1e+06] s, read-only
    oil_ramp_s: 0.0
    # plant model: nonlinear (eqs 2-4) or linear (eqs 1, 5) [1], one of nonlinear, linear, read-only
    model: 'nonlinear'
    # parameter profile (docs/calibration.md) [1], one of effective, as-printed, read-only
    profile: 'effective'
    # m: piston plus engine valve mass (Table 1) [kg], (0, 10] kg
    moving_mass_kg: 0.05
    # k: valve spring constant, 25 N/mm [N/m], (0, 1e+07] N/m
    spring_rate_n_per_m: 25000.0
    # F_p: preloaded spring force (Table 1) [N], [0, 10000] N
    spring_preload_n: 50.0
    # maximum valve lift (Table 1) [m], (0, 0.05] m
    max_lift_m: 0.0071
    # piston diameter; A1 = pi d^2 / 4 (Table 1) [m], (0, 0.2] m
    piston_diameter_m: 0.012
    # piston rod diameter; A2 = A1 - pi d_rod^2 / 4 [m], (0, 0.2] m
    rod_diameter_m: 0.008
    # P_s: effective supply pressure (Table 1 prints 100 MPa, see docs/calibration.md) [Pa], (0, 1e+09] Pa
    supply_pressure_pa: 20000000.0
    # tank (return line) gauge pressure [Pa], [0, 1e+07] Pa
    tank_pressure_pa: 0.0
    # V1 at zero lift: forward chamber and lines [m^3], (0, 0.001] m^3
    dead_volume_1_m3: 1.0e-06
    # V2 at full lift: return chamber and lines [m^3], (0, 0.001] m^3
    dead_volume_2_m3: 1.0e-06
    # beta_e / beta_oil: entrained air and hose compliance [1], (0, 1]
    bulk_modulus_factor: 0.6
    # C at 40 degC (eqs 2, 3), laminar: scales with 1/mu [m^3/(s Pa)], [0, 1e-09] m^3/(s Pa)
    leakage_coeff_40_m3_per_s_pa: 2.0e-14
    # viscous seal friction at 40 degC, scales with mu [N s/m], [0, 10000] N s/m
    friction_b40_n_s_per_m: 5.0
    # turbulent discharge coefficient of the orifices [1], (0, 1]
    cq_max: 0.7
    # flow number above which orifices are fully turbulent [1], (0, 1e+06]
    lambda_turbulent: 12000.0
    # flow number below which orifice flow is laminar [1], (0, 100000]
    lambda_laminar: 50.0
    # n in Cq = cq_max (lambda/lambda_t)^n between laminar and turbulent (fitted to Figure 9) [1], [0, 1]
    transition_exponent: 0.28
    # A0 of the servo supply edge (eq 4) [m^2], (0, 0.001] m^2
    supply_orifice_area_m2: 1.76e-06
    # A0 of the servo tank edge [m^2], (0, 0.001] m^2
    tank_orifice_area_m2: 1.72e-06
    # orifice feeding the return chamber from the supply (eq 4, Q2) [m^2], (0, 0.001] m^2
    return_orifice_area_m2: 6.0e-06
    # command voltage of a fully open servo valve [V], (0, 100] V
    servo_max_voltage_v: 12.0
    # tau_delay: pure delay at 40 degC [s], [0, 0.05] s
    servo_delay_40_s: 5.0e-05
    # tau_delay = tau_40 (nu/nu_40)^e [1], [0, 1]
    servo_delay_visc_exponent: 0.1
    # first-order spool time constant [s], (0, 0.05] s
    servo_spool_time_constant_s: 0.0003
    # hydraulic snubbers fitted [], true or false
    snubber_enabled: true
    # closing snubber engages this far above the seat [m], (0, 0.01] m
    snubber_close_length_m: 0.001
    # closing snubber orifice area at the seat [m^2], (0, 0.001] m^2
    snubber_close_area_m2: 1.6e-07
    # area profile exponent of the closing snubber [1], (0, 4]
    snubber_close_exponent: 0.55
    # opening snubber engages this far below full lift [m], (0, 0.01] m
    snubber_open_length_m: 0.0003
    # opening snubber orifice area at full lift [m^2], (0, 0.001] m^2
    snubber_open_area_m2: 1.5e-06
    # area profile exponent of the opening snubber [1], (0, 4]
    snubber_open_exponent: 0.5
    # coefficient of restitution at the seat [1], [0, 1]
    restitution_seat: 0.3
    # coefficient of restitution at the full-lift stop [1], [0, 1]
    restitution_top: 0.3
    # impacts slower than this come to rest [m/s], (0, 1] m/s
    stick_velocity_mps: 0.02
    # lowest gauge pressure in a chamber [Pa], [-100000, 0] Pa
    cavitation_pressure_pa: -90000.0
    # F_supply of eq (5) in the linear model [N], (0, 1e+06] N
    linear_force_n: 260.0
    # b(T) of the linear model at 40 degC (Figure 9) [N s/m], (0, 10000] N s/m
    linear_b40_n_s_per_m: 40.0
    # b(T) = b_40 (nu/nu_40)^e; 0.267 gives 80 N s/m at -3 degC (Figure 9) [1], [0, 2]
    linear_b_visc_exponent: 0.267
    # internal sub-steps per sample (nonlinear model) [1], [1, 10000]
    substeps: 14
    laser:
      # quantisation step of the measured lift x_m (0 = ideal) [m], [0, inf) m
      resolution_m: 0.0
      # standard deviation of the Gaussian measurement noise (0 = none) [m], [0, inf) m
      noise_std_m: 0.0
      # seed of the noise generator (numpy default_rng) [1], [0, inf)
      seed: 0
      # clip the measured lift to [0, range_max_m] [1], true or false
      clip: false
      # measuring range of the sensor (OptoNCDT 1700-10) [m], (0, inf) m
      range_max_m: 0.01
    fault.laser_noise:
      # inject: Gaussian noise added to the laser lift x_m [1], true or false
      enabled: false
      # standard deviation of the added noise (10 x the OptoNCDT 1700-10 resolution of 0.5 um) [m], (0, 0.001] m
      std_m: 5.0e-06
    fault.laser_bias:
      # inject: constant offset of the laser lift x_m [1], true or false
      enabled: false
      # offset added to the measured lift [m], [-0.01, 0.01] m
      bias_m: 0.0001
    fault.laser_gain:
      # inject: gain error of the laser lift x_m (zero at the seat) [1], true or false
      enabled: false
      # measured lift = gain x lift [1], (0, 10]
      gain: 0.97
    fault.laser_dropout:
      # inject: laser samples lost: NaN, or the previous sample held [1], true or false
      enabled: false
      # nan: the sample is NaN; hold: the previous one is repeated [1], one of nan, hold
      mode: 'nan'
      # fraction of the samples lost (1: every sample, a span for the duration) [1], (0, 1]
      rate: 0.05
    fault.laser_stuck:
      # inject: the laser output freezes [1], true or false
      enabled: false
      # freeze at the value of the first faulty sample (else at value_m) [1], true or false
      hold: true
      # the frozen value when hold is false [m], [-0.01, 0.02] m
      value_m: 0.0
    fault.laser_resolution:
      # inject: coarser quantisation of the laser lift [1], true or false
      enabled: false
      # quantisation step of the measured lift [m], (0, 0.01] m
      resolution_m: 0.0002
    fault.servo_delay:
      # inject: added pure delay of the servo valve (Figure 6 tau_delay) [1], true or false
      enabled: false
      # added delay of the command at the servo valve (samples) [1], [1, 1000]
      samples: 3
    fault.servo_gain:
      # inject: reduced servo valve gain [1], true or false
      enabled: false
      # spool opening = gain x command / 12 V [1], (0, 1]
      gain: 0.6
    fault.servo_stuck:
      # inject: stuck spool: it stays where it is when the fault starts [1], true or false
      enabled: false
    fault.supply_drop:
      # inject: supply pressure P_s drop (eq 4), a step or a ramp [1], true or false
      enabled: false
      # P_s after the drop / nominal P_s [1], (0, 1]
      scale: 0.6
      # duration of the ramp to the dropped pressure (0: a step) [s], [0, 10000] s
      ramp_s: 0.0
    fault.leakage:
      # inject: leakage coefficient C of eqs (2)-(3) increased [1], true or false
      enabled: false
      # C / nominal C [1], [1, 1e+06]
      scale: 100.0
    fault.oil_step:
      # inject: oil temperature step (faster than any ramp): b(T) of eq 1 and the orifice flows [1], true or false
      enabled: false
      # added to the oil temperature (the result must stay within the oil model range, -20 to 100 degC) [degC], [-120, 120] degC
      step_c: -17.0
    fault.wire_drop:
      # inject: messages of a wire lost (every consumer alike); target * = every wire [1], true or false
      enabled: false
      # fraction of the messages lost [1], (0, 1]
      rate: 0.01
      # comma-separated input wires (servo_command); empty = every one [1], any text
      wires: ''
    fault.wire_delay:
      # inject: messages of a wire delivered late; target * = every wire [1], true or false
      enabled: false
      # added delay (samples) [1], [1, 1000]
      samples: 2
      # comma-separated input wires (servo_command); empty = every one [1], any text
      wires: ''
    fault.wire_duplicate:
      # inject: messages of a wire delivered twice; target * = every wire [1], true or false
      enabled: false
      # fraction of the messages duplicated [1], (0, 1]
      rate: 1.0
      # comma-separated input wires (servo_command); empty = every one [1], any text
      wires: ''
