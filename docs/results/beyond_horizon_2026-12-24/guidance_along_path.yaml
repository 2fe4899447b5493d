# Guidance planner (de Groot et al., ICRA 2023, Section III; Table I). Units in names and comments.
rate_hz: 20.0                # [Hz] guidance/trajectories publication rate
tick_on: predictions         # tick as predictions arrive (at most 1.11 x rate_hz), or: schedule
horizon_steps: 120           # N_PRM [steps] (Table I): 6 s at dt_s
dt_s: 0.05                   # [s] h: spacing of the published trajectory samples
seed: 0                      # numpy Generator seed of the PRM sampler
debug: false                 # fill the debug field (graph, paths, splines) every step

# Visibility-PRM (Algorithm 1)
max_samples: 40              # [samples] new samples per iteration
time_limit_ms: 0.0           # [ms] wall-clock limit of the sampling loop; 0 = off (deterministic)
sampling: arc                # arc: forward arc within velocity/acceleration limits; box: road box
arc_half_angle_rad: 1.2      # [rad] half opening of the forward arc
sample_time_margin_s: 0.2    # [s] samples are drawn with t in [margin, T - margin]
oversampling: 4              # candidates drawn per kept sample, filtered in one batch
check_acceleration: true     # ConnectionInvalid also rejects |dv/dt| above the robot's limits
segment_check: cv            # cv: obstacles linear over a segment; piecewise: per prediction step
topology: uvd                # topology comparison (Definition 1)
topology_check_dt_s: 0.1    # [s] spacing in time of the discrete s at which UVD lines are checked
replace_length: state_time   # Length of a connector path: state_time (time scaled by v_ref) or planar
max_trajectories: 8          # distinct guidance trajectories
max_search_paths: 64         # start-goal paths the depth-first search visits at most

clearance_margin_m: 0.1      # [m] discs of R = r + r_obs + this (beyond the paper): the MPCC keeps r + r_obs + 0.02 + up to 0.15 m of uncertainty
clearance_growth_mps: 0.1    # [m/s] reacting pedestrians: R grows with the check's time t by min(this * t, clearance_growth_max_m); 0: off (docs/worlds.md)
clearance_growth_max_m: 0.15 # [m] cap of that growth

# Goal
goal_lateral_step_m: 0.1     # [m] step of the search for the nearest collision-free goal
horizon_reductions: 2        # retries with a shorter horizon when no goal or no path is found
horizon_reduction_factor: 0.6  # [-] horizon multiplier per retry
beyond_horizon: along_path     # after a retry: straight (the spline's end velocity) | along_path (docs/worlds.md, "Known problem")
adaptive_horizon: true       # begin one reduction level above the previous iteration's (grows back)
multi_goal: true             # goal row across the road (beyond the paper; README.md in this folder, effect with the margin below: docs/results/README.md)
goal_count: 5                # [goals] goals in the row

# Propagation of segment/trajectory IDs
propagation: true            # false: no reintroduction, fresh IDs (ablation)
resample_min_time_s: 0.05    # [s] a reintroduced node with t below this is resampled halfway
reidentify_by_topology: true # a path with new segments takes the ID of a UVD-equivalent previous one (beyond the paper)
consistency_from_plan: false # T-MPC (method tmpc): consistency follows the class of the MPCC's selected plan (mpcc/plan)

smoothing:
  geometric_weight: 25.0     # J_geo (Table I)
  smoothness_weight: 10.0    # J_smooth
  obstacle_weight: 0.5       # J_obst
  velocity_weight: 0.01      # J_vel
  control_points: 20         # spline points (Table I)
  obstacle_range_m: 4.0      # [m] obstacles farther from a control point add no cost

selection:
  length_weight: 1.0         # w_L [1/m]
  velocity_weight: 100.0     # w_V [s/m]
  acceleration_weight: 100.0 # w_a [s^2/m]
  consistency_weight: 25.0   # w_c
  consistency_fraction: 0.3  # f [-]: a challenger must also be cheaper by f * J of the selected one (beyond the paper)
  acceleration_discount: 0.95  # alpha
  samples: 20                # [samples] at constant time intervals over the horizon
  goal_weight: 25.0          # [1/m] multi-goal: cost of a goal's lateral offset
