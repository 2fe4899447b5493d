# Static obstacles (docs/worlds.md): a pillar on the road's centre line and a box at the road's
# left edge beside its middle, among 8 random pedestrians (those of random-8: constant velocity,
# they do not see the obstacles). Guidance-MPCC finds the ways left and right of the pillar.
#   gmpcc bench --scenarios tests/system/pillars.yaml --methods lmpcc,guidance --runs 20
name: pillars-8
obstacles:
  - {disc: [8.0, 0.0], radius_m: 0.4}
  - {polygon: [[15.0, 1.5], [17.0, 1.5], [17.0, 3.0], [15.0, 3.0]]}
random: {count: 8}
