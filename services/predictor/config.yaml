# Pedestrian predictor (services/predictor): constant-velocity Kalman tracks. Units in the names.
rate_hz: 20                    # peds/predictions publication [Hz]
tick_on: detections            # tick as detections arrive (at most 1.11 x rate_hz), or: schedule
detections_timeout_s: 0.5      # publish only while the newest detections arrived less than this ago (and at least one did) [s]
horizon_steps: 120             # prediction steps (N_PRM, Table I) ...
dt_s: 0.05                     # ... of this length [s]: 6 s; step 0 is now
radius_m: null                 # pedestrian radius [m]; null: the world's (0.3 m)
measurement_std_m: 0.05        # detection noise std per axis [m] (EXPERIMENTS.md)
accel_psd_m2ps3: 0.02          # white acceleration noise power spectral density q [m^2/s^3]
initial_velocity_std_mps: 2.0  # velocity prior std of a new track [m/s]
track_timeout_s: 1.0           # delete a track not detected for this long [s]
gate_mahalanobis2: 30.0        # gate for id-less detections: squared Mahalanobis distance ...
gate_max_m: 2.0                # ... and Euclidean distance to the predicted position [m]
id_jump_m: 2.0                 # a detection with a known id this far away restarts its track [m]
anonymous_id_base: 1000000     # first id of tracks started from id-less detections
max_tracks: 256
