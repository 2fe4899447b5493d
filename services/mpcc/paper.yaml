# The paper's MPCC weights (de Groot et al., ICRA 2023, Table I) where gmpcc's defaults differ:
# the contouring weight when following a guidance trajectory (gmpcc: 0.15, docs/worlds.md).
# Every other field takes config.py's default (the same values as mpcc.yaml).
# Use: gmpcc bench --methods guidance --config mpcc=services/mpcc/paper.yaml --config guidance=services/guidance/paper.yaml
weights:
  contour_guidance: 0.5
