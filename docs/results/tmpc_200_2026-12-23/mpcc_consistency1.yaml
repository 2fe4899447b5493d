# tmpc with the consistency factor 1.0 (no discount of the class followed last), every planner in
# the run's own process (docs/tmpc.md, "Fewer guided planners")
tmpc:
  workers: 0
  consistency_factor: 1.0
