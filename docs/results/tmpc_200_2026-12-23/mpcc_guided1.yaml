tmpc:
  workers: 0
  guided_planners: 1
