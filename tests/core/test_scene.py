"""``assemble_scene`` finds the four roles in one pass; ``nearest`` is the rule it must keep
(the ego's lane and every other one, ahead and behind, merging vehicles counted in both their
lanes, ties to the first listed, the sensing range bumper to bumper)."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from afep_sumo.core.scene import (
    Agent,
    FrenetState,
    RoadInfo,
    VehicleState,
    assemble_scene,
    nearest,
)

ROAD = RoadInfo(length=420.0, closed=True, r1=67.0, lane_offsets=(0.0, 3.0, 6.0), lane_width=3.0,
                goal_s=420.0)


def _agent(s: float, lane: int, merging: int | None, length: float, vid: str) -> Agent:
    st_ = VehicleState(0.0, 0.0, 0.0, 5.0, 0.0, 0.0, 0.0, length, 1.8)
    return Agent(st_, FrenetState(s, ROAD.lane_offsets[lane], 5.0, 0.0), lane, vid, merging)


# integer arc lengths make ties (equal distances ahead and behind) common
NEIGHBOUR = st.tuples(st.integers(-40, 40).map(float), st.integers(0, 2),
                      st.one_of(st.none(), st.integers(0, 2)), st.sampled_from([5.0, 7.0]))


@settings(max_examples=300, deadline=None)
@given(ego_lane=st.integers(0, 2), others=st.lists(NEIGHBOUR, max_size=12),
       sensing=st.sampled_from([math.inf, 10.0, 25.0]))
def test_the_one_pass_roles_are_nearest_s(ego_lane: int, others: list, sensing: float) -> None:
    ego = _agent(0.0, ego_lane, None, 5.0, "SV")
    near = [_agent(s, lane, m, length, f"v{i}") for i, (s, lane, m, length) in enumerate(others)]
    scene = assemble_scene(0.0, ego, near, ROAD, 1.0 / 67.0, sensing_range=sensing)

    def rule(lane: int, ahead: bool) -> Agent | None:
        return nearest(near, lane, ego, ahead=ahead, sensing_range=sensing)

    assert scene.front is rule(ego_lane, True)
    assert scene.rear is rule(ego_lane, False)
    for k in range(3):
        if k == ego_lane:
            continue
        assert scene.adjacent_leaders[k] is rule(k, True)
        assert scene.adjacent_followers[k] is rule(k, False)
