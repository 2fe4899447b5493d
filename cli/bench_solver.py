"""`gmpcc bench solver`: the MPCC's solver against the plain CasADi Opti + ipopt formulation of
the same problem, on the same recorded inputs, in one run.

1. Record: a closed loop of a scenario (default random-16, seed 0) driven by the MPCC with the
   configured solver and oracle constant-velocity predictions; the robot is
   `services.robot_bridge.sim_robot.SimulatedRobot` (exact unicycle). Every solver call's inputs
   (warm start, parameters, bounds) are kept, and the whole MPCC update time of each step.
2. Replay: each recorded input is solved by the chosen solver and by Opti + ipopt, interleaved
   step by step (the machine's speed drifts: compare in the same run).
3. Cost: per step, the objective of the chosen solver's solution vs the converged (ipopt)
   optimum of the same problem (open-loop gap); and the closed-loop cost
   sum_t [w_c e_c^2 + w_l e_l^2 + w_v (v - v_ref)^2 + w_a a^2 + w_w omega^2] of the recorded run
   vs the same scenario driven by the converged solver (`solver: ipopt`).
"""
from __future__ import annotations

import json

import numpy as np

from common.config import WorldConfig
from common.geometry import Polyline
from common.messages import PedestrianPredictions, ReferencePath
from common.stats import summary


def add_arguments(parser, kind: str) -> None:
    parser.add_argument("--steps", type=int, default=300, help="closed-loop steps to record (0.05 s each)")
    parser.add_argument("--scenario", default="random-16", help="scenario name or YAML file")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--config", default=None, help="MPCC config YAML (default services/mpcc/mpcc.yaml)")
    parser.add_argument("--solver", default=None, choices=("rti", "sqp", "ipopt"),
                        help="the solver under test (default: the config's)")
    parser.add_argument("--no-closed-loop-reference", action="store_true",
                        help="skip the closed-loop run with the converged solver")
    parser.add_argument("--cost-seeds", type=int, default=1,
                        help="closed-loop cost comparison over this many seeds (seed, seed+1, ...)")
    parser.add_argument("--json", default=None, metavar="PATH", help="write the figures as JSON")


def _stats(ms) -> dict:
    s = summary(ms, ("count", "p50", "p95", "max", "mean"))
    n = s.pop("count")
    return {"n": n, **s} if n else {"n": 0}


def closed_loop(mpcc, scenario, seed: int, steps: int, world: WorldConfig, record: bool):
    """Run the scenario; return (records of solver inputs, update ms, closed-loop cost, outcome)."""
    from services.robot_bridge.config import RobotBridgeConfig
    from services.robot_bridge.sim_robot import SimulatedRobot

    peds = scenario.instantiate(seed)
    path = ReferencePath(stamp_s=0.0, road_width_m=scenario.road_width_m, v_ref_mps=world.v_ref_mps,
                         waypoints_m=scenario.waypoints_m)
    poly = Polyline(scenario.waypoints_m)
    robot = SimulatedRobot(world.robot)
    bridge = RobotBridgeConfig()   # the bridge's rule for the emergency deceleration
    h = mpcc.h
    records, update_ms, statuses = [], [], []
    if record:
        inner = mpcc.solver.solve

        def spy(w0, p, lbw, ubw):
            records.append((w0.copy(), p.copy(), lbw.copy(), ubw.copy()))
            return inner(w0, p, lbw, ubw)

        mpcc.solver.solve = spy
    mpcc.reset()
    wts = mpcc.config.weights
    cost = 0.0
    min_clear = np.inf
    d_need = world.robot.radius_m + world.pedestrian_radius_m
    t = 0.0
    outcome = "timeout"
    try:
        for _ in range(steps):
            st = robot.state(t)
            pos = peds.futures(t, h, 120)
            pred = PedestrianPredictions(stamp_s=t, dt_s=h, radius_m=world.pedestrian_radius_m,
                                         ids=np.arange(peds.count), positions_m=pos,
                                         velocities_mps=peds.velocities_mps.copy(),
                                         covariances_m2=np.zeros((peds.count, pos.shape[1], 2, 2)))
            if peds.count:
                min_clear = min(min_clear, float(np.min(np.linalg.norm(pos[:, 0] - [st.x_m, st.y_m], axis=1)) - d_need))
            res = mpcc.step(st, pred, path, None, t)
            update_ms.append(res.compute_ms)
            statuses.append(res.status)
            c = res.command
            s = poly.project(np.array([st.x_m, st.y_m]))
            e = np.array([st.x_m, st.y_m]) - poly.point(s)
            tan = poly.tangent(s)
            e_c, e_l = tan[0] * e[1] - tan[1] * e[0], 0.0   # lag is zero at the projection
            cost += (wts.contour * e_c ** 2 + wts.lag * e_l ** 2 + wts.velocity * (st.v_mps - path.v_ref_mps) ** 2
                     + wts.acceleration * c.accel_mps2 ** 2 + wts.angular_velocity * c.omega_radps ** 2)
            robot.apply(c.accel_mps2, c.omega_radps, emergency=bridge.allows_emergency(c.status))
            robot.step(h)
            t += h
            if poly.past_end(np.array([robot.x_m, robot.y_m])):
                outcome = "success"
                break
    finally:
        if record:
            mpcc.solver.solve = inner
    return records, update_ms, cost, {"outcome": outcome, "time_s": t, "min_clearance_m": min_clear,
                                      "braking_steps": sum(s.startswith("braking") for s in statuses),
                                      "steps": len(statuses)}


def run(args, kind: str) -> int:
    from sim.scenarios import load_scenario
    from services.mpcc.config import load_config
    from services.mpcc.core import Mpcc
    from services.mpcc.solver import OptiIpopt, make_solver

    world = WorldConfig()
    overrides = {"solver": args.solver} if args.solver else {}
    config = load_config(args.config, **overrides)
    scenario = load_scenario(args.scenario)
    print(f"bench solver: {scenario.name} seed {args.seed}, solver {config.solver}, "
          f"N={config.horizon_steps}, {config.max_pedestrians} pedestrian slots, collision {config.collision}")
    mpcc = Mpcc(config, world)
    records, update_ms, cl_cost, info = closed_loop(mpcc, scenario, args.seed, args.steps, world, record=True)
    print(f"recorded {len(records)} solver inputs; closed loop: {info['outcome']} at {info['time_s']:.2f} s, "
          f"min clearance {info['min_clearance_m']:.3f} m, braking steps {info['braking_steps']}")
    pb = mpcc.problem
    chosen = make_solver(pb, config)
    opti = OptiIpopt(pb, config.dt_s)
    ms_chosen, ms_opti, gaps, fail_c, fail_o = [], [], [], 0, 0
    j_chosen, j_opti = 0.0, 0.0
    for (w0, p, lbw, ubw) in records:
        a = chosen.solve(w0, p, lbw, ubw)
        b = opti.solve(w0, p, lbw, ubw)
        ms_chosen.append(a.solve_ms)
        ms_opti.append(b.solve_ms)
        fail_c += not a.ok
        fail_o += not b.ok
        if a.ok and b.ok:
            ja = float(pb.cost(a.w, p))
            jb = float(pb.cost(b.w, p))
            gaps.append((ja - jb) / max(abs(jb), 1e-9))
            j_chosen += ja
            j_opti += jb
    s_c, s_o = _stats(ms_chosen), _stats(ms_opti)
    s_u = _stats(update_ms)
    ratio = s_o["p50"] / s_c["p50"] if s_c.get("p50") else float("nan")
    g = np.asarray(gaps)
    gap = summary(g, ("p50", "p95", "max"), empty=None)
    out = {"scenario": scenario.name, "seed": args.seed, "solver": config.solver, "steps": len(records),
           "closed_loop": info, "update_ms": s_u, "solve_ms": {config.solver: s_c, "opti_ipopt": s_o},
           "ratio_opti_over_chosen_p50": ratio, "failures": {config.solver: fail_c, "opti_ipopt": fail_o},
           "open_loop_cost_gap": {"aggregate": (j_chosen - j_opti) / max(abs(j_opti), 1e-9),
                                  "median": gap["p50"], "p95": gap["p95"], "max": gap["max"]}}
    print(f"{'':24s}{'p50 ms':>9s}{'p95 ms':>9s}{'max ms':>9s}")
    print(f"{'whole MPCC update':24s}{s_u['p50']:9.2f}{s_u['p95']:9.2f}{s_u['max']:9.2f}")
    print(f"{config.solver + ' solve':24s}{s_c['p50']:9.2f}{s_c['p95']:9.2f}{s_c['max']:9.2f}")
    print(f"{'Opti + ipopt solve':24s}{s_o['p50']:9.2f}{s_o['p95']:9.2f}{s_o['max']:9.2f}")
    print(f"ratio Opti+ipopt / {config.solver} (p50): {ratio:.1f}x; failures {fail_c} vs {fail_o}")
    if g.size:
        print(f"open-loop cost vs converged (Opti+ipopt optimum of the same problem): sum over steps "
              f"{100 * (j_chosen - j_opti) / max(abs(j_opti), 1e-9):+.3f} %, per-step median {100 * np.median(g):+.3f} %")
    if not args.no_closed_loop_reference and config.solver != "ipopt":
        # Different solvers may take different homotopies around the crowd: compare over seeds.
        ref = Mpcc(load_config(args.config, solver="ipopt"), world)
        rows = []
        for seed in range(args.seed, args.seed + max(1, args.cost_seeds)):
            if seed == args.seed:
                c_cost = cl_cost
            else:
                _, _, c_cost, _ = closed_loop(mpcc, scenario, seed, args.steps, world, record=False)
            _, _, r_cost, r_info = closed_loop(ref, scenario, seed, args.steps, world, record=False)
            rows.append({"seed": seed, config.solver: c_cost, "converged": r_cost,
                         "relative_gap": (c_cost - r_cost) / max(abs(r_cost), 1e-9), "converged_run": r_info})
            print(f"closed-loop cost seed {seed}: {config.solver} {c_cost:.4f} vs converged {r_cost:.4f} "
                  f"({100 * rows[-1]['relative_gap']:+.3f} %)")
        tot_c = sum(r[config.solver] for r in rows)
        tot_r = sum(r["converged"] for r in rows)
        out["closed_loop_cost"] = {"runs": rows, "total_relative_gap": (tot_c - tot_r) / max(abs(tot_r), 1e-9)}
        print(f"closed-loop cost over {len(rows)} seed(s): {100 * (tot_c - tot_r) / max(abs(tot_r), 1e-9):+.3f} %")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)
        print(f"wrote {args.json}")
    return 0
