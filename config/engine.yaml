# The engine of `ceva-bench run --engine CxV` (ceva_ros.core.engine.EngineConfig; docs/engine.md).
# Crank angles are degrees after the cylinder's own firing TDC (gas-exchange TDC at 360).

# Cylinders in firing order, 720/C crank degrees apart (a permutation of 1..C; leave it out for
# the usual order of the cylinder count: 1-3-4-2 for four, 1-5-3-6-2-4 for six).
# firing_order: 1-3-4-2

# Desired valve-open and valve-close command angles per valve type (open in [0, 720), close
# after it, less than 720 later). Middle of the usual four-stroke ranges (Heywood 1988, ch. 6).
timing:
  intake: {open_deg: 350.0, close_deg: 590.0}
  exhaust: {open_deg: 130.0, close_deg: 370.0}

# Manufacturing spread: relative standard deviation of each valve's plant parameter (normal law
# truncated at 3 sigma, drawn with `seed`): friction damping [0, 1], preload and supply [0, 0.3].
spread:
  friction_b40_n_s_per_m: 0.3
  spring_preload_n: 0.1
  supply_pressure_pa: 0.04
seed: 1

# The oil is this much warmer at the last cylinder than at cylinder 1 (linear along the rail).
rail_gradient_c: 6.0
