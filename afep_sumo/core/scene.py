"""The planner's view of the world: vehicle states in the paper's form and in the road frame.

These plain, frozen records are the contract between the simulator side (which fills them)
and the numerical core (which reads them). No SUMO types cross this boundary.

Conventions
-----------
- Positions are the vehicle's geometric centre [m] in the global frame.
- Headings are mathematical: radians, counter-clockwise from the +x axis.
- Frenet coordinates are relative to one reference path of the road: ``s`` arc length [m],
  ``d`` lateral offset [m], positive to the left of the driving direction.
- On a closed road the caller *unwraps* neighbours' ``s`` so that a vehicle ahead of the
  ego has ``s > ego.s`` and one behind has ``s < ego.s`` (gaps never straddle the seam).
- Lanes are numbered like SUMO lane indices: 0 is the rightmost lane. The paper's lane
  number is the index + 1.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

# Frozen records that are cheap to build (the per-step path builds a dozen a step): a frozen
# dataclass's generated __init__ stores each field through object.__setattr__ (about 0.12 us a
# field, 1.1 us for a 9-field record); fast_init gives it one with the same signature and
# defaults that writes the instance's __dict__ directly (0.4 us). Everything else stays: the
# record is still frozen (assigning a field raises FrozenInstanceError), compares, hashes,
# prints, pickles and works with dataclasses.replace as before. fast_replace is
# dataclasses.replace for such a record without the call of __init__.
T = TypeVar("T")


def fast_init(cls: type[T]) -> type[T]:
    """Give a frozen, non-slotted dataclass without ``__post_init__``, ``default_factory``
    or keyword-only fields an ``__init__`` that fills ``__dict__`` directly."""
    params = getattr(cls, "__dataclass_params__", None)
    if params is None or not params.frozen or "__slots__" in cls.__dict__ \
            or hasattr(cls, "__post_init__"):
        raise TypeError(f"{cls.__name__}: fast_init needs a frozen dataclass without slots "
                        "and __post_init__")
    namespace: dict[str, Any] = {}
    args = []
    store = "_record_fields_"  # a local name no field has
    body = [f"    {store} = _record_self_.__dict__"]
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        if not f.init or f.kw_only or f.default_factory is not dataclasses.MISSING:
            raise TypeError(f"{cls.__name__}.{f.name}: fast_init needs plain init fields")
        if f.default is dataclasses.MISSING:
            args.append(f.name)
        else:
            namespace[f"_default_{f.name}"] = f.default
            args.append(f"{f.name}=_default_{f.name}")
        if f.name in (store, "_record_self_"):
            raise TypeError(f"{cls.__name__}.{f.name}: a name fast_init uses")
        body.append(f"    {store}[{f.name!r}] = {f.name}")
    exec(f"def __init__(_record_self_, {', '.join(args)}):\n" + "\n".join(body), namespace)
    init = namespace["__init__"]
    init.__qualname__ = f"{cls.__qualname__}.__init__"
    init.__module__ = cls.__module__
    init.__doc__ = cls.__init__.__doc__
    cls.__init__ = init  # type: ignore[method-assign]
    return cls


def fast_replace(obj: T, **changes: Any) -> T:
    """``dataclasses.replace(obj, **changes)`` for a record of a :func:`fast_init` class (no
    ``__post_init__``, every field plain): a copy of its fields with ``changes`` applied."""
    new = object.__new__(type(obj))
    fields = new.__dict__
    fields.update(obj.__dict__)
    fields.update(changes)
    return new


@fast_init
@dataclass(frozen=True)
class VehicleState:
    """Eq. 2: X = [x, y, theta, v, a, kappa, psi_dot] plus the vehicle's footprint."""

    x: float  # [m]
    y: float  # [m]
    heading: float  # theta [rad]
    speed: float  # v [m/s]
    accel: float  # a [m/s^2]
    curvature: float  # kappa [1/m]
    yaw_rate: float  # psi_dot [rad/s]
    length: float = 5.0  # [m]
    width: float = 1.8  # [m]


@fast_init
@dataclass(frozen=True)
class FrenetState:
    """A vehicle in the road frame (eqs. 5-8): position, rates and accelerations."""

    s: float  # [m]
    d: float  # [m]
    s_dot: float  # [m/s]
    d_dot: float  # [m/s]
    s_ddot: float = 0.0  # [m/s^2]
    d_ddot: float = 0.0  # [m/s^2]


@fast_init
@dataclass(frozen=True)
class Agent:
    """One vehicle as the planner sees it: global state, road-frame state and lane."""

    state: VehicleState
    frenet: FrenetState
    lane: int  # lane index (0 = rightmost)
    vid: str = ""
    #: The lane this vehicle is changing into (SUMO's blinker or lane-change state, or a
    #: lateral speed carrying it over the line), None when it keeps its lane.
    merging_into: int | None = None
    #: How far its body reaches to either side of its centre across the road [m]: half its
    #: width and length projected with its heading against the road's
    #: (:func:`~afep_sumo.core.safety.lateral_half_extent`); 0 = not measured, half its width.
    #: SUMO turns a slow vehicle that changes lanes by 14-20 deg, so its rear corner stays in
    #: the lane it leaves well after its centre has crossed the line.
    half_extent: float = 0.0

    def lateral_reach(self) -> float:
        """Half the body's extent across the road [m], at least half its width."""
        half_w = 0.5 * self.state.width
        return self.half_extent if self.half_extent > half_w else half_w

    def lanes(self) -> tuple[int, ...]:
        """Every lane the vehicle occupies now or is predicted to occupy (its lane first)."""
        if self.merging_into is None or self.merging_into == self.lane:
            return (self.lane,)
        return (self.lane, self.merging_into)


@dataclass(frozen=True)
class RoadInfo:
    """What the planner needs of the road besides its reference path.

    ``lane_offsets[k]`` is lane k's centre offset d [m] from the reference path.
    ``r1`` is the paper's reference radius R1 [m]; on the ring it is the reference path's
    radius (length / 2 pi), and the paper's polar angle of a vehicle is ``s / r1``.
    ``goal_s`` is the arc length of the goal [m] (U_a's theta_goal * r1).
    """

    length: float  # reference path length [m]
    closed: bool
    r1: float  # [m]
    lane_offsets: tuple[float, ...]  # [m]
    lane_width: float  # [m]
    goal_s: float  # [m]


@fast_init
@dataclass(frozen=True)
class Scene:
    """Eq. 1: Xi = [X_ego, X_front, X_rear, X_adjacent] for one decision instant.

    ``ref_curvature`` is the reference path's curvature at the ego's s [1/m] (positive for a
    left curve). ``front``/``rear`` are the leader/follower in the ego's lane. The neighbour
    fields are None when no such vehicle is within the sensing range; ``adjacent_leaders[k]`` and
    ``adjacent_followers[k]`` are the leader and follower of the ego's position in lane k,
    for every lane k other than the ego's (None when absent). A vehicle merging into lane k
    (``Agent.merging_into``) counts as a vehicle of lane k too. ``others`` holds every observed
    neighbour (the ones named above included): the planner's safety constraints cover all of
    them, so a vehicle alongside the ego that is neither the nearest leader nor the nearest
    follower of its lane is never dropped.
    """

    time: float  # [s]
    ego: Agent
    front: Agent | None
    rear: Agent | None
    adjacent_leaders: dict[int, Agent | None]
    adjacent_followers: dict[int, Agent | None]
    road: RoadInfo
    ref_curvature: float  # [1/m]
    others: tuple[Agent, ...] = ()


def road_frame_state(s: float, d: float, speed: float, accel: float, heading: float,
                     psi: float, kappa_r: float) -> FrenetState:
    """Eqs. 5-6: a vehicle's road-frame state from its global speed, acceleration and heading.

    ``psi`` and ``kappa_r`` are the reference path's heading [rad] and curvature [1/m] at
    ``s``; ``s_dot = v cos(theta - psi) / (1 - kappa_r d)``, ``d_dot = v sin(theta - psi)``
    (and the same with the acceleration), the scale floored at 1e-9.
    """
    scale = max(1.0 - kappa_r * d, 1e-9)
    err = heading - psi
    return FrenetState(
        s=s, d=d,
        s_dot=speed * math.cos(err) / scale, d_dot=speed * math.sin(err),
        s_ddot=accel * math.cos(err) / scale, d_ddot=accel * math.sin(err),
    )


def nearest(candidates: Sequence[Agent], lane: int, ego: Agent, *, ahead: bool,
            sensing_range: float = math.inf) -> Agent | None:
    """The vehicle of lane ``lane`` (its own, or the one it enters) nearest the ego along the
    road, ahead (``s >= s_ego``) or behind, within ``sensing_range`` bumper to bumper [m]."""
    best: Agent | None = None
    best_ds = math.inf
    for a in candidates:
        if lane not in a.lanes():
            continue
        ds = a.frenet.s - ego.frenet.s
        if (ds >= 0.0) != ahead:
            continue
        if abs(ds) - 0.5 * (a.state.length + ego.state.length) > sensing_range:
            continue
        if abs(ds) < best_ds:
            best, best_ds = a, abs(ds)
    return best


_NONE_FOUND: tuple[float, Agent | None] = (math.inf, None)


def assemble_scene(time: float, ego: Agent, near: Sequence[Agent], road: RoadInfo,
                   ref_curvature: float, *, sensing_range: float = math.inf,
                   keep_others: bool = True) -> Scene:
    """Eq. 1's scene from the ego and the vehicles near it: which of them leads or follows in
    which lane is decided by the scene's own lanes and arc lengths (:func:`nearest`);
    ``keep_others`` keeps them all in :attr:`Scene.others`."""
    # one pass over the vehicles for the four roles (what :func:`nearest` finds for each,
    # tie-breaking included: the first vehicle at the smallest distance)
    lanes = [k for k in range(len(road.lane_offsets)) if k != ego.lane]
    s_e = ego.frenet.s
    len_e = ego.state.length
    best: dict[tuple[int, bool], tuple[float, Agent | None]] = {}
    for a in near:
        ds = a.frenet.s - s_e
        dist = abs(ds)
        if dist - 0.5 * (a.state.length + len_e) > sensing_range:
            continue
        ahead = ds >= 0.0
        for lane in a.lanes():
            key = (lane, ahead)
            if dist < best.get(key, _NONE_FOUND)[0]:
                best[key] = (dist, a)

    def found(lane: int, ahead: bool) -> Agent | None:
        return best.get((lane, ahead), _NONE_FOUND)[1]

    return Scene(
        time=time, ego=ego,
        front=found(ego.lane, True),
        rear=found(ego.lane, False),
        adjacent_leaders={k: found(k, True) for k in lanes},
        adjacent_followers={k: found(k, False) for k in lanes},
        road=road, ref_curvature=ref_curvature, others=tuple(near) if keep_others else (),
    )
