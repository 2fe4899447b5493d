"""T-MPC++ selection (de Groot et al., T-RO 2024; the footnote of Section IV-B of the ICRA 2023
paper: "run a local planner for each guidance trajectory in parallel and choose the best one").

Plain functions on plain data, no solver inside:

- `rank_trajectories`: the guidance trajectories in the order the guidance planner itself ranks
  them, its selection cost J_select (services/guidance/selection.py, with its consistency term);
  its trajectories are distinct by construction (UVD-distinct, one per topology class);
- `assign_trajectories`: which of the K best a guided planner follows: planner j the j-th best
  (so planner 0 always follows the guidance's own choice), or with `keep_class` a planner keeps
  the trajectory ID (topology class) it followed while that ID is among the K best;
- `common_objective`: one cost for every plan (the LMPCC cost with respect to the reference path),
  so that plans of planners with different contouring paths and weights compare like with like;
- `select_plan`: among the feasible plans the lowest objective wins; the plan of the planner that
  follows the previously selected class has its objective multiplied by the consistency factor;
- `select_guided_first` (objective 'guidance'): the guided plans compared by the J_select of the
  guidance trajectory each follows, the unguided plans only when no guided plan is feasible;
- `select_choice_first`: the plan of the guidance's own choice whenever it is feasible, the
  others by `select_guided_first` only when it is not; `choice_decides`: whether that plan
  is chosen already, whatever the planners still solving bring.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from common.geometry import Polyline
from services.mpcc.config import MpccWeights
from services.mpcc.model import project_points

UNGUIDED_CLASS = -1     # the class of the plan of the MPCC without guidance (LMPCC)


@dataclass
class Candidate:
    """One planner's outcome of one tick: its class (the guidance trajectory ID it followed, or
    UNGUIDED_CLASS), whether its plan may be sent, its objective [-] and whatever the caller
    attaches (`payload`: the plan)."""

    planner: int
    cls: int
    feasible: bool
    objective: float
    payload: object = field(default=None, repr=False)
    clear: bool = True          # its plan clear of the predicted pedestrians (status 'ok')


def rank_trajectories(costs: np.ndarray) -> np.ndarray:
    """Indices of the guidance trajectories by increasing J_select (ties: lower index first)."""
    return np.argsort(np.asarray(costs, float), kind="stable")


def assign_trajectories(ids: np.ndarray, costs: np.ndarray, previous_ids: list[int],
                        k: int, keep_class: bool = False) -> list[int]:
    """The trajectory index (into `ids`) each of the k guided planners follows, -1 for none.

    The k best trajectories by `costs` are followed, planner j the j-th best. With `keep_class`
    planner j keeps `previous_ids[j]` (the ID it followed) when that ID is among them, the others
    take the remaining ones in rank order."""
    ids = np.asarray(ids)
    best = [int(i) for i in rank_trajectories(costs)[:k]]
    if not keep_class:
        return best + [-1] * (k - len(best))
    out = [-1] * k
    free = []
    taken = set()
    for j in range(k):
        prev = previous_ids[j] if j < len(previous_ids) else -1
        match = [i for i in best if int(ids[i]) == prev and i not in taken] if prev >= 0 else []
        if match:
            out[j] = match[0]
            taken.add(match[0])
        else:
            free.append(j)
    rest = [i for i in best if i not in taken]
    for j, i in zip(free, rest):
        out[j] = i
    return out


def common_objective(states: np.ndarray, inputs: np.ndarray, reference: Polyline, v_ref_mps: float,
                     weights: MpccWeights) -> float:
    """sum_k w_c e_c,k^2 + w_v (v_k - v_ref)^2 + sum_k w_a a_k^2 + w_omega omega_k^2 of a plan
    (states (N+1, 5) [m, m, rad, m/s, m], inputs (N, 2) [m/s^2, rad/s]) with e_c the lateral
    distance [m] to the reference path and the LMPCC weights (`weights.contour`): the MPCC's
    J_local (Sec. IV) without the lag term, whose progress variable differs between planners."""
    _, foot, tang = project_points(reference, states[:, :2])
    e = states[:, :2] - foot
    e_c = tang[:, 0] * e[:, 1] - tang[:, 1] * e[:, 0]
    j = weights.contour * np.sum(e_c ** 2) + weights.velocity * np.sum((states[:, 3] - v_ref_mps) ** 2)
    j += weights.acceleration * np.sum(inputs[:, 0] ** 2) + weights.angular_velocity * np.sum(inputs[:, 1] ** 2)
    return float(j)


def select_plan(candidates: list[Candidate], previous_cls: int | None,
                consistency_factor: float) -> Candidate | None:
    """The feasible candidate of lowest objective, the objective of the one of class
    `previous_cls` multiplied by `consistency_factor` (T-MPC++: 0.75); None when none is
    feasible (the caller brakes). Non-finite objectives count as infeasible."""
    best, best_score = None, np.inf
    for c in candidates:
        if not c.feasible or not np.isfinite(c.objective):
            continue
        score = c.objective * (consistency_factor if previous_cls is not None and c.cls == previous_cls
                               else 1.0)
        if score < best_score:
            best, best_score = c, score
    return best


def select_guided_first(candidates: list[Candidate], previous_cls: int | None,
                        consistency_factor: float) -> Candidate | None:
    """Objective 'guidance': `select_plan` among the guided candidates (class >= 0, objective the
    guidance planner's J_select [-] of the trajectory followed, Sec. III-E); only when none of them
    is feasible, `select_plan` among the unguided ones (objective: their common objective).

    Why: the common objective is the unguided planner's own cost (its contouring weight, v_ref),
    so under it the unguided plan wins almost every update and T-MPC++ drives as LMPCC; ranked by
    the guidance's global cost the guided plan of the guidance's own choice wins whenever it is
    feasible (Guidance-MPCC's plan), the next-ranked feasible class when it is not, and the
    unguided plan is the fallback before braking."""
    guided = [c for c in candidates if c.cls != UNGUIDED_CLASS]
    best = select_plan(guided, previous_cls, consistency_factor)
    if best is not None:
        return best
    return select_plan([c for c in candidates if c.cls == UNGUIDED_CLASS], previous_cls,
                       consistency_factor)


def select_choice_first(candidates: list[Candidate], previous_cls: int | None,
                        consistency_factor: float, choice_cls: int | None = None) -> Candidate | None:
    """Objective 'guidance' with `tmpc.follow_guidance_choice`: the feasible candidate of class
    `choice_cls` (the guidance planner's own choice, the lowest J_select) when there is one;
    otherwise `select_guided_first`, the class selected last with the consistency factor.

    Why: the guidance's J_select already carries its consistency penalty for leaving the class
    selected last (Sec. III-E; with `consistency_from_plan` that is the class the robot follows),
    so the guidance's choice has been made sticky once; discounting the class selected last a
    second time kept the robot in a way the guidance had left (random-16, docs/tmpc.md). The
    factor still decides among the other classes when the choice's plan is not feasible."""
    c = _choice(candidates, choice_cls)
    return c if c is not None else select_guided_first(candidates, previous_cls, consistency_factor)


def _choice(candidates: list[Candidate], choice_cls: int | None) -> Candidate | None:
    if choice_cls is not None and choice_cls != UNGUIDED_CLASS:
        for c in candidates:
            if c.cls == choice_cls and c.feasible and np.isfinite(c.objective):
                return c
    return None


def choice_decides(candidates: list[Candidate], choice_cls: int | None) -> Candidate | None:
    """The candidate that `select_clear_first` with `select_choice_first` picks whatever other
    candidates come: the guidance's choice when its plan is clear (then it is among the clear
    ones, and the choice wins among them). None: the others may decide. With it a controller
    sends the command before the rest of its planners have answered."""
    return _choice([c for c in candidates if c.clear], choice_cls)


def select_clear_first(candidates: list[Candidate], previous_cls: int | None,
                       consistency_factor: float, select=select_plan) -> Candidate | None:
    """`select` among the candidates whose plan is clear of the predicted pedestrians; only when
    none is, among every feasible one (an 'escape': a plan that leaves a margin the robot is
    already inside, services/mpcc/core.py). Why: ranked together, the guidance's best class won
    with an escape plan through a pedestrian while another class's plan was clear (random-8
    seed 180, docs/tmpc.md)."""
    clear = [c for c in candidates if c.clear]
    return (select(clear, previous_cls, consistency_factor)
            or select(candidates, previous_cls, consistency_factor))
