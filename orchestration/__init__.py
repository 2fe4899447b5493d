"""Orchestration of service processes, above the services and the simulator: `processes`
(start and stop a group by PID), `diagnostics` (the services' timing over a run), `mission`
(a real-time mission of the processes, judged by `sim.judge`)."""
