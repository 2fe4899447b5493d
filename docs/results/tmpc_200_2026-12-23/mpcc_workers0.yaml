# services/mpcc/mpcc.yaml with every planner of a tmpc run solved in its own process
# (the lockstep outcomes do not depend on it; docs/tmpc.md, "2026-12-23")
tmpc:
  workers: 0
