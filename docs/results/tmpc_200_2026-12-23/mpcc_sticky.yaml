# services/mpcc/mpcc.yaml with the selection of before 2026-12-24 (docs/tmpc.md, "2026-12-24"):
# the consistency factor on every plan, each guided planner keeping its class
tmpc:
  follow_guidance_choice: false
  assignment: keep_class
