# tmpc with one guided planner (and the unguided one) instead of four, every planner in the run's
# own process (docs/tmpc.md, "Fewer guided planners")
tmpc:
  workers: 0
  guided_planners: 1
