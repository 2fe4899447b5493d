# A 1 m wide corridor blocked by a pedestrian who stands in it (tests/system/test_mission.py):
# the robot (0.65 m wide) cannot pass the pedestrian (0.6 m wide), so a mission along it makes no
# progress and the robot bridge aborts it. The corridor runs along y = 0 past x = 25 m, where
# the test's robot stands after its first mission; the pedestrian waits at x = 33 m.
#   gmpcc inject --scenario tests/system/corridor.yaml
#   gmpcc go --to 50,0 --width 1 --wait
name: corridor
reference_path: [[0, 0], [50, 0]]
road_width_m: 1.0
time_limit_s: 60
pedestrians:
  - {start: [33, 0], goal: [33, 0], speed_mps: 0.0}
detection_noise_std_m: 0.0
