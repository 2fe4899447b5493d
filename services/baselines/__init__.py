"""Baseline controllers that are not the paper's planner: ORCA (the crowd-navigation baseline) and
a pure-pursuit follower blind to pedestrians (for testing the framework)."""
