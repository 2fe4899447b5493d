# tmpc with two guided planners (and the unguided one), every planner in the run's own process
# (docs/tmpc.md, "Fewer guided planners")
tmpc:
  workers: 0
  guided_planners: 2
  # the selection as measured (the defaults before 2026-12-24, mpcc_sticky.yaml)
  follow_guidance_choice: false
  assignment: keep_class
