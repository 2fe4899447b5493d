# MPCC (services/mpcc): defaults of the paper's Table I; units in comments.
horizon_steps: 40            # N_MPCC [steps]
dt_s: 0.05                   # h [s]
rate_hz: 20.0                # node update rate [Hz]
tick_on: [predictions, guidance]  # tick as predictions arrive, once the guidance planned around them is in too
                             # (while it keeps pace; at most 0.4 period later; at most 1.11 x rate_hz);
                             # or: predictions (guidance used at the next tick) | schedule
max_pedestrians: 16          # nearest pedestrians by predicted distance; unused slots are dummies
collision: linearised        # linearised (paper, A^T p <= b) | nonconvex (||p - o|| >= r + r_obs, LMPCC baseline of [Brito 2019])
solver: sqp                  # sqp (Gauss-Newton SQP, hpipm; measured best, see README) | rti (one Gauss-Newton step per update) | ipopt (reference)
sqp_max_iterations: 3        # solver sqp: at most this many QPs per update (1.4 on average in random-16)
sqp_tolerance: 0.05          # solver sqp: stop when max |step| below this [m, rad, m/s]
max_extra_iterations: 2      # rti/sqp: more Gauss-Newton steps when the plan check refuses a plan (collision margin)
qp_max_iterations: 50        # hpipm interior-point iterations per QP
qp_mode: speed_abs           # hpipm preset: speed_abs (measured fastest here, same solutions) | speed | balance | robust
regularisation: 1.0e-6       # added to the Gauss-Newton Hessian diagonal [-]
weights:                     # Table I (relative weights; errors in m, m/s, m/s^2, rad/s)
  contour: 0.01              # LMPCC contouring [1/m^2]
  contour_guidance: 0.15     # contouring when following a guidance trajectory [1/m^2] (paper: 0.5; docs/worlds.md)
  lag: 0.01                  # lag [1/m^2]
  velocity: 0.3              # velocity tracking [s^2/m^2]
  acceleration: 0.05         # [s^4/m^2]
  angular_velocity: 0.05     # [s^2/rad^2]
slack:                       # soft constraints: cost = linear * s + quadratic * s^2
  road_linear: 100.0         # [1/m]
  road_quadratic: 10.0       # [1/m^2]
  collision_linear: 1000.0   # [1/m]   (exact penalty: collision constraints stay hard when they can be met)
  collision_quadratic: 100.0 # [1/m^2]
spline:                      # contouring path: C1 cubic Hermite segments in arc length s, re-fitted each update
  segments: 8                # [-]
  segment_length_m: 1.0      # [m]
  back_m: 0.5                # window starts this far behind the robot [m]
guidance_max_age_s: 0.3      # older guidance -> LMPCC on the reference path [s]; 0.5 switched 0.51-0.54 s after a crash (docs/faults.md)
stop_approach_m: 8.0         # a 'stop' path's last metres without guidance (LMPCC on the path), so the robot stops at the end point, not beside it [m]
predictions_max_age_s: 0.5   # older or lost predictions -> pedestrians unknown, reduced speed [s]
predictions_forget_age_s: 6.0  # predictions older than this are not used for constraints at all [s]; 2 s left the robot blind in a 3 s link cut (docs/faults.md)
unknown_speed_mps: 0.25      # speed cap while pedestrians are unknown [m/s]; 0.5 grazed a pedestrian once in 6 link cuts (docs/faults.md)
predictions_required: true   # no predictions received yet = pedestrians unknown (speed cap), not an empty road: the predictor or detector may not be up yet; false only without any predictor
safety_margin_m: 0.02        # added to r + r_obs in the collision constraints (absorbs the RTI linearisation error) [m]
static_obstacle_slots: 2     # static obstacles (the path's): half-spaces through the nearest boundary points of this many per stage [-]
static_margin_m: 0.05        # kept beyond the robot's radius from a static obstacle [m]
uncertainty_sigmas: 1.0      # the constraints also keep this many std devs of each predicted position (Kalman covariance) [-]
uncertainty_margin_max_m: 0.15  # cap of that margin (the far end of the horizon is re-planned anyway) [m]
margin_growth_mps: 0.0      # reacting pedestrians: a margin min(this * t_k, margin_growth_max_m) growing with the prediction's lead time t_k, added to the one above [m/s]; 0: off
margin_growth_max_m: 0.3    # cap of that margin [m]
collision_tolerance_m: 0.0   # the plan check refuses a plan closer than r + r_obs - this to a predicted pedestrian [m]
turn_in_place_range_m: 0.5   # braking, once at rest: turn in place away from a pedestrian predicted within r + r_obs + this of the robot [m]; 0: never
turn_to_path_rad: 1.5707963267948966  # at rest and facing more than this away from the path's direction: turn in place towards it first [rad]; pi: never
backward_limit_m: 1.0        # a plan ending more than this behind its start along the reference path is not sent: brake, then turn to the path's direction at rest [m]
command_valid_for_s: 0.25    # VelocityCommand.valid_for_s [s]
init_from_guidance: true     # initialise the solver from the guidance trajectory when its selected ID changes
planner: mpcc                # mpcc | tmpc (T-MPC++: several planners, best plan selected; method tmpc sets it)
tmpc:                        # planner tmpc (services/mpcc/tmpc.py, docs/tmpc.md)
  guided_planners: 4         # K: MPCCs following the K best distinct guidance trajectories (by J_select)
  unguided: true             # plus one MPCC without guidance (T-MPC++)
  consistency_factor: 0.75   # objective multiplier of the planner following the previously selected class
  objective: guidance        # guidance (J_select of the followed class; unguided as fallback) | common (every plan under one cost) | own (each solve's optimum)
  follow_guidance_choice: true  # objective guidance: the guidance's own choice wins when feasible, the factor decides among the rest
  assignment: rank           # rank (planner j follows the j-th best) | keep_class (a planner keeps its class while among the K best)
  continue_without_guidance: true  # no usable guidance: the last selected guided planner goes on as LMPCC
  workers: 1                 # worker processes; this process solves a share too (0: all here)
  worker_timeout_s: 5.0      # an answer later than this drops the worker [s]
  command_when_decided: true  # Zenoh workers: the command goes out once the plan of the guidance's choice is clear
