collision: linearised
collision_tolerance_m: 0.0
command_valid_for_s: 0.25
dt_s: 0.05
guidance_max_age_s: 0.3
horizon_steps: 40
init_from_guidance: true
margin_growth_max_m: 0.3
margin_growth_mps: 0.0
max_extra_iterations: 2
max_pedestrians: 16
planner: mpcc
predictions_forget_age_s: 6.0
predictions_max_age_s: 0.5
predictions_required: true
qp_max_iterations: 50
qp_mode: speed_abs
rate_hz: 20.0
regularisation: 1.0e-06
safety_margin_m: 0.02
slack:
  collision_linear: 1000.0
  collision_quadratic: 100.0
  road_linear: 100.0
  road_quadratic: 10.0
solver: sqp
spline:
  back_m: 0.5
  segment_length_m: 1.0
  segments: 8
sqp_max_iterations: 3
sqp_tolerance: 0.05
static_margin_m: 0.05
static_obstacle_slots: 2
stop_approach_m: 8.0
tick_on:
- predictions
- guidance
tmpc:
  consistency_factor: 0.75
  continue_without_guidance: true
  guided_planners: 4
  objective: guidance
  unguided: true
  worker_timeout_s: 5.0
  workers: 1
turn_in_place_range_m: 0.5
uncertainty_margin_max_m: 0.15
uncertainty_sigmas: 1.0
unknown_speed_mps: 0.25
weights:
  acceleration: 0.05
  angular_velocity: 0.05
  contour: 0.01
  contour_guidance: 0.5
  lag: 0.01
  velocity: 0.6
