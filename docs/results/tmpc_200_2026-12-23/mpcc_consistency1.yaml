# tmpc with the consistency factor 1.0 (no discount of the class followed last), every planner in
# the run's own process (docs/tmpc.md, "Fewer guided planners")
tmpc:
  workers: 0
  consistency_factor: 1.0
  # the selection as measured (the defaults before 2026-12-24, mpcc_sticky.yaml)
  follow_guidance_choice: false
  assignment: keep_class
