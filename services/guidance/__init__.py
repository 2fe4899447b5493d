"""Global guidance (de Groot et al., ICRA 2023, Section III): topologically distinct guidance
trajectories in state-time for the MPCC.

Modules: `config` (GuidanceConfig, config.yaml), `obstacles` (state-time discs, the vectorised
segment test), `topology` (TopologyComparator, UVD of Definition 1), `prm` (Algorithm 1 and the
depth-first search), `smoothing` (step 1 closed-form QP, step 2 cubic splines), `selection`
(J_select), `core` (GuidancePlanner: propagation of segment/trajectory IDs, goal, stages),
`node` (the service), `plotting` (figures from recorded debug data; never called by the core).
What goes beyond the paper, and why: README.md in this folder.
"""
