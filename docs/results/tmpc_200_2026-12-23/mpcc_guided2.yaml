# tmpc with two guided planners (and the unguided one), every planner in the run's own process
# (docs/tmpc.md, "Fewer guided planners")
tmpc:
  workers: 0
  guided_planners: 2
