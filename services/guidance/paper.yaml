# The paper's guidance planner (de Groot et al., ICRA 2023) without what gmpcc adds beyond it
# (services/guidance/README.md): one goal, discs of R = r + r_obs (no margin, no growth), IDs from
# segments only, the constant consistency penalty w_c. Every other field takes config.py's default (the same values
# as config.yaml).
# Use: gmpcc bench --methods guidance --config guidance=services/guidance/paper.yaml
multi_goal: false
clearance_margin_m: 0.0
clearance_growth_mps: 0.0
reidentify_by_topology: false
selection:
  consistency_fraction: 0.0
