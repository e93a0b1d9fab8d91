"""The lane-change trigger (eq. 24).

A lane change into an adjacent lane fires when all three hold::

    u_b > u_b_threshold               (the front vehicle presses)
    u_c < u_c_threshold and Phi = 1   (the target gap is safe: Phi gates, see below)
    u_a(current) > u_a(adjacent)      (the adjacent lane attracts more)

U_a, U_b, U_c are the fields of :mod:`afep_sumo.core.fields` (eqs. 9-14). The feasibility
Phi (the gap acceptance inside U_c) is a gate of its own: U_c = ratio * Phi can be small with an
unacceptable gap when the ratio's numerator is near 0, so "the target lane is safe" also needs
Phi = 1 (both required gaps there). Both U_a values
evaluate the same ego state against each lane's own reference, so they are comparable.
Among the lanes that fire the one with the lowest U_a is chosen; when none fires the lane with
the lowest U_a + U_c is reported as the candidate. Ties go to the left lane (higher index, the
passing side).
"""

from __future__ import annotations

from dataclasses import dataclass

from afep_sumo.core.fields import (
    LaneChangeRisk,
    SceneFields,
    adjacent_lanes,
    lane_preference_key,
)
from afep_sumo.core.params import PlannerParams
from afep_sumo.core.scene import Scene, fast_init

__all__ = ["LaneAssessment", "TriggerDecision", "evaluate_trigger"]


@fast_init
@dataclass(frozen=True)
class LaneAssessment:
    """The trigger's view of one adjacent lane.

    Attributes
    ----------
    lane : int
        Lane index.
    u_a : float
        U_a of the ego against this lane's reference [-].
    risk : LaneChangeRisk
        U_c and its parts for a change into this lane.
    cond_c, cond_a : bool
        ``u_c < u_c_threshold`` and ``u_a(current) > u_a``.
    fires : bool
        All three conditions (with the scene-wide ``cond_b``).
    """

    lane: int
    u_a: float
    risk: LaneChangeRisk
    cond_c: bool
    cond_a: bool
    fires: bool

    @property
    def u_c(self) -> float:
        return self.risk.u_c


@fast_init
@dataclass(frozen=True)
class TriggerDecision:
    """Outcome of eq. 24 for one scene.

    Attributes
    ----------
    fire : bool
        Start a lane change now.
    target_lane : int or None
        The lane to change into when ``fire``, else None.
    candidate_lane : int or None
        The lane whose terms are reported (the target when firing, else the adjacent lane
        with the lowest U_a + U_c); None when there is no adjacent lane.
    u_a_current, u_a_adjacent, u_b, u_c : float
        The fields for the current lane and the candidate lane [-]. Without an adjacent lane
        ``u_a_adjacent = u_a_current`` and ``u_c = 0``.
    u_total : float
        U_a(current) + U_b + U_c(candidate) [-].
    cond_b, cond_c, cond_a : bool
        The three conditions of eq. 24 for the candidate lane (``cond_c`` and ``cond_a`` are
        False without an adjacent lane).
    per_lane : tuple of LaneAssessment
        Every adjacent lane, left first.
    """

    fire: bool
    target_lane: int | None
    candidate_lane: int | None
    u_a_current: float
    u_a_adjacent: float
    u_b: float
    u_c: float
    u_total: float
    cond_b: bool
    cond_c: bool
    cond_a: bool
    per_lane: tuple[LaneAssessment, ...]


def evaluate_trigger(scene: Scene, params: PlannerParams) -> TriggerDecision:
    """Eq. 24: decide whether to start a lane change, and into which lane.

    Parameters
    ----------
    scene : Scene
    params : PlannerParams
        Uses ``u_b_threshold``, ``u_c_threshold`` and the field parameters.

    Returns
    -------
    TriggerDecision
    """
    fields = SceneFields(scene, params)
    u_a_cur = fields.attraction(scene.ego.lane)
    u_b = fields.front_repulsion()
    cond_b = u_b > params.u_b_threshold

    per_lane = []
    for k in adjacent_lanes(scene):
        u_a = fields.attraction(k)
        risk = fields.lane_change_risk(k)
        # Phi gates: the target lane is safe only when every required gap is there (Phi = 1),
        # whatever the ratio of eq. 14 (which is near 0 when its numerator is)
        cond_c = risk.u_c < params.u_c_threshold and risk.phi <= 1.0
        cond_a = u_a_cur > u_a
        per_lane.append(LaneAssessment(k, u_a, risk, cond_c, cond_a, cond_b and cond_c and cond_a))

    if not per_lane:
        return TriggerDecision(
            fire=False, target_lane=None, candidate_lane=None, u_a_current=u_a_cur,
            u_a_adjacent=u_a_cur, u_b=u_b, u_c=0.0, u_total=u_a_cur + u_b, cond_b=cond_b,
            cond_c=False, cond_a=False, per_lane=(),
        )

    firing = [a for a in per_lane if a.fires]
    if firing:
        best = min(firing, key=lambda a: lane_preference_key(a.lane, a.u_a))
    else:
        best = min(per_lane, key=lambda a: lane_preference_key(a.lane, a.u_a + a.u_c))
    return TriggerDecision(
        fire=best.fires,
        target_lane=best.lane if best.fires else None,
        candidate_lane=best.lane,
        u_a_current=u_a_cur,
        u_a_adjacent=best.u_a,
        u_b=u_b,
        u_c=best.u_c,
        u_total=u_a_cur + u_b + best.u_c,
        cond_b=cond_b,
        cond_c=best.cond_c,
        cond_a=best.cond_a,
        per_lane=tuple(per_lane),
    )
