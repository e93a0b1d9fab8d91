"""Every coefficient and limit of the AFEP planner: default, unit, range and meaning, in one place.

Each field of :class:`PlannerParams` is declared by the :class:`Group` of its concept (the
fields U_a, U_b, U_c; the trigger; the vehicle-dynamics limits; the lane-change trajectory of
the planner; IPSO; the closed-loop controller) with its default, its unit, its range and what it
means, side by side. :func:`check_params` validates a parameter set against these declarations
(every construction runs it, so a bad value raises :class:`ParamError` naming the parameter);
the scenario file's ``[planner]`` table is read against the same declarations
(:mod:`afep_sumo.scenario.config`) and the format reference, ``docs/scenarios.md``, is generated
from them (:mod:`afep_sumo.scenario.schema`). Nothing else in the package holds a planner
constant. Equation numbers follow the project's numbering of the paper (eqs. 1-25, see
``docs/paper_mapping.md``, which also holds the reading behind each group).

The parameters stay one flat, frozen record (``params.n_particles``), so that every function of
the core takes one argument; :meth:`PlannerParams.concept` gives one concept's values.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from enum import StrEnum
from typing import Any

#: The concepts, in the order of the paper's pipeline.
CONCEPTS: tuple[str, ...] = ("fields", "trigger", "dynamics", "planner", "ipso", "controller")
_SPEC = "afep_sumo.param"


class SteerReference(StrEnum):
    """What the steering limit ``delta_max_deg`` bounds (eq. 18)."""

    ROAD = "road"  # the steering the manoeuvre adds to road following
    ABSOLUTE = "absolute"  # the whole steering angle


class Kernel(StrEnum):
    """The IPSO implementation (:mod:`afep_sumo.core.ipso_kernel`)."""

    AUTO = "auto"  # numba when it imports (else numpy, with one warning)
    NUMBA = "numba"
    NUMPY = "numpy"


class LateralProfile(StrEnum):
    """What the lane change's lateral quintic is a function of."""

    TIME = "time"  # d(t), eq. 15 as the paper writes it
    ARC = "arc"  # d(sigma), sigma = (s - s0) / (s(T) - s0): a path whatever the speed along it


class IdmForm(StrEnum):
    """How car following combines IDM's free-road and interaction terms."""

    IDM = "idm"  # a (1 - (v / v0)^delta - (s* / s)^2), Treiber, Hennecke and Helbing 2000
    IDM_PLUS = "idm_plus"  # a min(1 - (v / v0)^delta, 1 - (s* / s)^2), Schakel et al. 2010


class ParamError(ValueError):
    """A planner parameter out of its declared range (``name``: the field, ``problem``: what is
    wrong, as one phrase)."""

    def __init__(self, name: str, problem: str) -> None:
        self.name = name
        self.problem = problem
        super().__init__(f"planner.{name}: {problem}")


@dataclass(frozen=True)
class ParamSpec:
    """What one parameter is: its group, unit and range, and what it means.

    Numbers are valid in ``[lo, hi]`` (``(lo, hi]`` when ``lo_open``); strings are one of
    ``choices``.
    """

    group: Group
    unit: str
    lo: float
    hi: float
    lo_open: bool
    choices: tuple[str, ...] | None
    doc: str


@dataclass(frozen=True)
class Group:
    """A group of parameters of one concept (one of :data:`CONCEPTS`), titled as in the docs."""

    concept: str
    title: str

    def param(self, default: Any, unit: str, lo: float = 0.0, hi: float = 1e9, *,
              lo_open: bool = False, choices: tuple[str, ...] | None = None,
              doc: str) -> Any:
        """A dataclass field with this default and its :class:`ParamSpec` as metadata."""
        spec = ParamSpec(self, unit, lo, hi, lo_open, choices, doc)
        return field(default=default, metadata={_SPEC: spec})


U_A = Group("fields", "lane-keeping attraction U_a (eq. 9)")
U_B = Group("fields", "front-vehicle repulsion U_b (eqs. 10-13)")
U_C = Group("fields", "lane-change risk U_c (eq. 14) and feasibility Phi")
TRIGGER = Group("trigger", "lane-change trigger (eq. 24)")
DYNAMICS = Group("dynamics", "vehicle and dynamics limits (eq. 18)")
TRAJECTORY = Group("planner", "lane-change trajectory (eqs. 15-17) and its decision variables")
IPSO = Group("ipso", "IPSO (eqs. 19-23)")
CONTROLLER = Group("controller", "closed-loop controller (issue 4)")


@dataclass(frozen=True)
class PlannerParams:
    """The planner's parameters (see the module docstring); validated on construction."""

    # --- lane-keeping attraction U_a (eq. 9) --------------------------------------------------
    alpha: float = U_A.param(0.1, "-", doc="strength of the goal term")
    goal_angle_deg: float = U_A.param(360.0, "deg", 0.0, 3600.0, lo_open=True,
                                      doc="theta_goal: one lap, back at Exit 2")
    beta: float = U_A.param(1.0, "-", doc="strength of the reference-tracking term")
    w_lat: float = U_A.param(0.25, "1/m^2", doc="W entry for (d - d_lane)^2")
    w_speed: float = U_A.param(1.0, "s^2/m^2", doc="W entry for (v - v_ref)^2")
    w_heading: float = U_A.param(10.0, "1/rad^2", doc="W entry for (heading error)^2")
    desired_speed_mps: float = U_A.param(5.0, "m/s", 0.0, 70.0, lo_open=True,
                                         doc="the ego's desired speed v_des")
    lane_horizon_m: float = U_A.param(60.0, "m",
                                      doc="a lane's leader within this distance limits its v_ref")

    # --- front-vehicle repulsion U_b (eqs. 10-13) ---------------------------------------------
    gamma0: float = U_B.param(10.0, "-", doc="baseline repulsion strength gamma_0")
    gamma_alpha: float = U_B.param(0.5, "-", doc="alpha of eq. 12 (ego-speed weight)")
    gamma_beta: float = U_B.param(0.5, "-", doc="beta of eq. 12 (front-speed weight)")
    v_safe_mps: float = U_B.param(5.0, "m/s", 0.0, 70.0, lo_open=True,
                                  doc="reference safe speed v_safe")
    sigma0_m: float = U_B.param(10.0, "m", 0.0, 1000.0, lo_open=True,
                                doc="baseline spatial decay sigma_0")
    sigma_lambda: float = U_B.param(0.5, "-", doc="lambda of eq. 13")
    delta_theta_deg: float = U_B.param(5.0, "deg", 0.0, 180.0, lo_open=True,
                                       doc="angular safety threshold Delta-theta")
    min_gap_angle_deg: float = U_B.param(0.1, "deg", 0.0, 180.0, lo_open=True,
                                         doc="floor of the angular gap in Delta-theta/gap")

    # --- lane-change risk U_c (eq. 14) and feasibility Phi ------------------------------------
    lambda_c: float = U_C.param(1.0, "-", doc="lane-change field strength lambda")
    xi_mps_per_rad: float = U_C.param(20.0, "m/s/rad", doc="xi: converts angles to speeds")
    min_denominator_mps: float = U_C.param(0.1, "m/s", 0.0, 100.0, lo_open=True,
                                           doc="floor of the gap-growth denominator")
    phi_gain: float = U_C.param(100.0, "-", doc="growth of Phi per unit relative gap shortfall")
    gap_min_m: float = U_C.param(2.0, "m", 0.0, 1e9, lo_open=True,
                                 doc="standstill gap s0 of the gap acceptance")
    lead_time_gap_s: float = U_C.param(0.5, "s",
                                       doc="required gap to the target-lane leader per ego speed")
    follow_time_gap_s: float = U_C.param(1.0, "s",
                                         doc="required gap to the target-lane follower per its "
                                             "speed")
    follow_safe_decel_mps2: float = U_C.param(3.0, "m/s^2", 0.0, 1e9, lo_open=True,
                                              doc="follower braking assumed for closing speed")
    virtual_gap_m: float = U_C.param(100.0, "m",
                                     doc="a missing target-lane vehicle stands this far away")

    # --- lane-change trigger (eq. 24) ---------------------------------------------------------
    u_b_threshold: float = TRIGGER.param(2.0, "-",
                                         doc="eq. 24: the front vehicle presses when U_b exceeds "
                                             "this")
    u_c_threshold: float = TRIGGER.param(0.5, "-",
                                         doc="eq. 24: the target lane is safe below this U_c (and "
                                             "Phi = 1)")

    # --- vehicle and dynamics limits (eq. 18) -------------------------------------------------
    wheelbase_m: float = DYNAMICS.param(2.7, "m", 0.5, 10.0, doc="kinematic bicycle wheelbase L")
    lr_m: float = DYNAMICS.param(1.5, "m", 0.1, 10.0, doc="centre of gravity to rear axle")
    g_mps2: float = DYNAMICS.param(9.81, "m/s^2", 0.1, 100.0, doc="gravitational acceleration g")
    a_y_max_g: float = DYNAMICS.param(0.4, "g", 0.0, 5.0, lo_open=True, doc="|a_y| <= 0.4 g")
    mu: float = DYNAMICS.param(0.8, "-", 0.0, 5.0, lo_open=True,
                               doc="road friction coefficient: |yaw rate| <= mu g / v_x")
    beta_max_deg: float = DYNAMICS.param(10.0, "deg", 0.0, 90.0, lo_open=True,
                                         doc="|side slip| <= 10 deg")
    delta_max_deg: float = DYNAMICS.param(2.0, "deg", 0.0, 90.0, lo_open=True,
                                          doc="|steering| <= 2 deg, on the reference below")
    steer_reference: SteerReference = DYNAMICS.param(
        SteerReference.ROAD, "", choices=tuple(SteerReference),
        doc="what delta_max_deg limits: \"road\" the steering the manoeuvre adds to road "
            "following, \"absolute\" the whole angle")
    accel_min_mps2: float = DYNAMICS.param(-4.0, "m/s^2", -50.0, 0.0,
                                           doc="longitudinal limits of a plan")
    accel_max_mps2: float = DYNAMICS.param(2.0, "m/s^2", 0.0, 50.0, lo_open=True,
                                           doc="hardest acceleration of a plan")
    max_speed_mps: float = DYNAMICS.param(15.0, "m/s", 0.0, 70.0, lo_open=True,
                                          doc="speed bound of any plan")

    # --- lane-change trajectory (eqs. 15-17) and its decision variables -----------------------
    lc_duration_min_s: float = TRAJECTORY.param(2.0, "s", 0.1, 60.0,
                                                doc="shortest lane-change duration T")
    lc_duration_max_s: float = TRAJECTORY.param(30.0, "s", 0.1, 60.0,
                                                doc="long: |manoeuvre steer| <= 2 deg needs ~37 m "
                                                    "of travel for 3 m (18 s at 2 m/s, 25 s at "
                                                    "1.5 m/s); the duration term of J keeps T "
                                                    "short")
    lc_end_speed_delta_mps: float = TRAJECTORY.param(3.0, "m/s",
                                                     doc="v_end in [v0 - delta, max(v0, v_des)]")
    lc_speed_delay_max: float = TRAJECTORY.param(0.6, "-", 0.0, 0.95,
                                                 doc="upper bound of the speed-ramp delay r, in "
                                                     "[0, 1)")
    lateral_profile: LateralProfile = TRAJECTORY.param(
        LateralProfile.TIME, "", choices=tuple(LateralProfile),
        doc="\"time\": the lateral quintic d(t) of eq. 15; \"arc\": a quintic in the share "
            "of the change's road travelled (experimental, numpy kernel only), so the path's "
            "curvature does not depend on how the speed varies along it")
    arc_below_mps: float = TRAJECTORY.param(
        1.0, "m/s", 0.0, 70.0,
        doc="a lane change planned from below this speed (or re-planned from an arc plan) "
            "uses the arc form whatever lateral_profile says: the time form's d(t) has no "
            "speed to spread its path over, so from rest its curvature is unbounded and no "
            "change from a crawl fits the steering limit; those plans run on the numpy "
            "kernel; 0 = never")
    plan_samples: int = TRAJECTORY.param(25, "-", 3, 1000,
                                         doc="time samples per candidate trajectory")
    safety_gap_m: float = TRAJECTORY.param(2.0, "m",
                                           doc="bumper gap kept to predicted neighbours along a "
                                               "plan")
    safety_time_gap_s: float = TRAJECTORY.param(0.5, "s",
                                                doc="plus this time gap times the follower's speed")
    plan_gap_buffer_m: float = TRAJECTORY.param(
        0.3, "m", doc="a new plan keeps this much more than safety_gap_m, and "
                      "plan_gap_growth_mps more per second into the plan, than the re-check of "
                      "a plan being followed asks for: slack for the predictions' errors (a "
                      "dawdling PV), so that small ones do not abort the change")
    plan_gap_growth_mps: float = TRAJECTORY.param(
        0.15, "m/s", doc="growth of the new plan's gap buffer per second into the plan")
    merging_accel_mps2: float = TRAJECTORY.param(
        1.5, "m/s^2", doc="a vehicle behind that changes lanes itself is predicted to "
                          "accelerate this hard (it may be pulling out to pass)")
    follower_yield_decel_mps2: float = TRAJECTORY.param(1.0, "m/s^2",
                                                        doc="a faster follower is predicted to "
                                                            "brake this hard at most, down to the "
                                                            "ego's speed (SUMO's followers brake "
                                                            "for a vehicle entering their lane); "
                                                            "0 = followers keep their speed")
    rear_follow_decel_mps2: float = TRAJECTORY.param(
        2.0, "m/s^2", doc="the faster follower in the ego's own lane is predicted to brake as "
                          "a car follower: enough to match the ego's speed within the gap it "
                          "has beyond the required one, at most this hard (SUMO's Krauss "
                          "followers brake up to 4.5 m/s^2); 0 = only the yield above")

    # --- IPSO (eqs. 19-23) --------------------------------------------------------------------
    kernel: Kernel = IPSO.param(
        Kernel.AUTO, "", choices=tuple(Kernel),
        doc="IPSO implementation: \"numba\" (compiled), \"numpy\", \"auto\" = numba when it "
            "imports (falls back to numpy with one warning)")
    n_particles: int = IPSO.param(30, "-", 1, 10000, doc="IPSO swarm size")
    n_iterations: int = IPSO.param(50, "-", 1, 100000, doc="IPSO iteration budget T of eq. 19")
    w_max: float = IPSO.param(0.9, "-", doc="eq. 19: inertia weight at the first iteration")
    w_min: float = IPSO.param(0.4, "-", doc="eq. 19: inertia weight at the last iteration")
    c1_start: float = IPSO.param(2.5, "-", doc="eq. 19: cognitive factor at the first iteration")
    c1_end: float = IPSO.param(0.5, "-", doc="eq. 19: cognitive factor at the last iteration")
    c2_start: float = IPSO.param(0.5, "-", doc="eq. 19: social factor at the first iteration")
    c2_end: float = IPSO.param(2.5, "-", doc="eq. 19: social factor at the last iteration")
    v_clamp_frac: float = IPSO.param(0.2, "-", 0.0, 10.0, lo_open=True,
                                     doc="|particle velocity| <= this fraction of the bound range")
    cost_w1: float = IPSO.param(1.0, "-", doc="weight of J1 (terminal position)")
    cost_w2: float = IPSO.param(1.0, "-", doc="weight of J2 (lateral acceleration)")
    cost_w3: float = IPSO.param(1.0, "-", doc="weight of J3 (yaw rate)")
    cost_w4: float = IPSO.param(1.0, "-", doc="weight of J4 (side slip)")
    cost_w5: float = IPSO.param(1.0, "-", doc="weight of J5 (steering)")
    cost_w_duration: float = IPSO.param(1.0, "-",
                                        doc="weight of J6 = T / lc_duration_scale_s (brisk "
                                            "changes)")
    lc_duration_scale_s: float = IPSO.param(2.0, "s", 0.0, 1000.0, lo_open=True,
                                            doc="T that costs as much as one limit at its bound")
    cost_w_speed: float = IPSO.param(1.0, "-",
                                     doc="weight of J7 = |v_end - v_ref| / max(v_ref, 1 m/s)")
    penalty_scale: float = IPSO.param(100.0, "-", doc="multiplies the adaptive penalty weights L_j")
    early_stop_tol: float = IPSO.param(1e-06, "-",
                                       doc="relative gbest improvement counted as no progress")
    early_stop_patience: int = IPSO.param(10, "-", 0, 100000,
                                          doc="iterations without progress before stopping; 0 = "
                                              "never")

    # --- closed-loop controller (issue 4) -----------------------------------------------------
    replan_period_s: float = CONTROLLER.param(0.5, "s", 0.0, 3600.0, lo_open=True,
                                              doc="re-check an active lane change at this period")
    abort_duration_s: float = CONTROLLER.param(3.0, "s", 0.1, 60.0,
                                               doc="an aborted change returns to its lane in this "
                                                   "time")
    abort_heading_max_deg: float = CONTROLLER.param(8.0, "deg", 0.0, 45.0, lo_open=True,
                                                    doc="or longer, so the body turns at most "
                                                        "this much against the lane (a sharp turn "
                                                        "at low speed swings the rear into the "
                                                        "other lane)")
    idm_time_gap_s: float = CONTROLLER.param(1.5, "s", 0.0, 10.0, lo_open=True,
                                             doc="car following between lane changes (IDM)")
    idm_min_gap_m: float = CONTROLLER.param(2.0, "m", doc="IDM standstill gap s0")
    idm_accel_mps2: float = CONTROLLER.param(1.5, "m/s^2", 0.0, 20.0, lo_open=True,
                                             doc="IDM maximum acceleration a")
    idm_decel_mps2: float = CONTROLLER.param(2.0, "m/s^2", 0.0, 20.0, lo_open=True,
                                             doc="IDM comfortable deceleration b")
    idm_delta: float = CONTROLLER.param(4.0, "-", doc="IDM acceleration exponent delta")
    idm_form: IdmForm = CONTROLLER.param(
        IdmForm.IDM_PLUS, "", choices=tuple(IdmForm),
        doc="\"idm_plus\" (IDM+, Schakel et al. 2010): a min(1 - (v/v0)^delta, 1 - "
            "(s*/s)^2), which drives at the desired speed behind a distant leader; \"idm\": "
            "a (1 - (v/v0)^delta - (s*/s)^2), which stays below it there")
    idm_coolness: float = CONTROLLER.param(
        0.99, "-", 0.0, 1.0,
        doc="coolness c of the ACC model (Kesting, Treiber and Helbing 2010): where IDM "
            "brakes harder than the constant-acceleration heuristic needs (a gap that is short "
            "but not closing fast, a cut-in), the two are blended, so the ego does not "
            "over-brake; 0 = plain IDM")
    jerk_max_mps3: float = CONTROLLER.param(1.5, "m/s^3", 0.0, 100.0, lo_open=True,
                                            doc="lane keeping raises its acceleration at most "
                                                "this fast")
    emergency_decel_mps2: float = CONTROLLER.param(7.5, "m/s^2", 0.0, 20.0, lo_open=True,
                                                   doc="hardest braking lane keeping may use")
    retry_after_fallback_s: float = CONTROLLER.param(0.5, "s",
                                                     doc="after a fallback, the trigger may plan "
                                                         "again")
    run_up_max_m: float = CONTROLLER.param(
        0.0, "m", doc="after a fallback behind a slower front vehicle, hold back up to this "
                      "much further from it, so the change can start at the target lane's "
                      "speed (the run-up, see control.afep.AfepController); 0 = off (the "
                      "default: it slows the ego where the target lane is free, see "
                      "docs/safety.md)")
    run_up_decel_mps2: float = CONTROLLER.param(
        1.0, "m/s^2", doc="hardest braking used to open the run-up gap")
    standoff_below_mps: float = CONTROLLER.param(
        1.0, "m/s", 0.0, 70.0,
        doc="a front vehicle slower than this (standing, crawling) is stood off: lane "
            "keeping stops far enough behind it for a change within the steering limit to "
            "clear it, and plans that change whenever the other lane is safe and attracts "
            "(eq. 24 without its U_b condition; see control.afep.AfepController); "
            "0 = off")
    merge_yield_decel_mps2: float = CONTROLLER.param(
        2.0, "m/s^2", 0.0, 20.0,
        doc="a vehicle in the next lane that signals into the ego's lane but does not reach "
            "into it yet is yielded to braking at most this hard (SUMO's drivers signal, "
            "then wait for a gap); once its body is over the line it is followed like any "
            "leader, as hard as safety needs; 0 = followed like any leader from the signal on")
    merge_yield_max_s: float = CONTROLLER.param(
        2.0, "s", 0.0, 3600.0,
        doc="the courtesy to a vehicle that signals into the ego's lane lasts at most this "
            "long: still only signalling after it, the vehicle is passed, not yielded to "
            "(SUMO's drivers that want the lane for speed and find no gap keep signalling; "
            "yielding to them for ever held the ego at their speed); once its body is over "
            "the line it is followed like any leader")
    reconsider_gain_mps: float = CONTROLLER.param(
        1.0, "m/s", doc="a lane change whose centre has not yet left its lane is taken back "
                        "when the lane it leaves now offers this much more reference speed "
                        "than the target (its front vehicle moved into the target lane); "
                        "0 = never")

    def __post_init__(self) -> None:
        check_params(self)
        # the choices as their enums (a scenario file gives strings; they compare equal)
        object.__setattr__(self, "steer_reference", SteerReference(self.steer_reference))
        object.__setattr__(self, "kernel", Kernel(self.kernel))
        object.__setattr__(self, "idm_form", IdmForm(self.idm_form))
        object.__setattr__(self, "lateral_profile", LateralProfile(self.lateral_profile))

    def concept(self, name: str) -> dict[str, Any]:
        """The values of one concept's parameters (``name`` one of :data:`CONCEPTS`)."""
        if name not in CONCEPTS:
            raise ValueError(f"unknown concept {name!r} (one of {', '.join(CONCEPTS)})")
        return {f.name: getattr(self, f.name) for f in fields(self)
                if f.metadata[_SPEC].group.concept == name}


def param_specs() -> dict[str, ParamSpec]:
    """Every parameter's declaration, in the order of :class:`PlannerParams`."""
    return {f.name: f.metadata[_SPEC] for f in fields(PlannerParams)}


_SPECS: tuple[tuple[str, ParamSpec], ...] = tuple(param_specs().items())
#: (name, lo, hi, lo_open) of the numeric parameters: the fast path of check_params
_NUMERIC: tuple[tuple[str, float, float, bool], ...] = tuple(
    (name, spec.lo, spec.hi, spec.lo_open) for name, spec in _SPECS if spec.choices is None)
_CHOICES: tuple[tuple[str, tuple[str, ...]], ...] = tuple(
    (name, spec.choices) for name, spec in _SPECS if spec.choices is not None)


def range_text(spec: ParamSpec) -> str:
    """``[lo, hi]`` or ``(lo, hi]`` of a numeric parameter, as error messages write it."""
    return f"{'(' if spec.lo_open else '['}{spec.lo:g}, {spec.hi:g}]"


def check_value(name: str, value: Any) -> None:
    """ParamError unless ``value`` is within the declared range (or choices) of ``name``."""
    spec = dict(_SPECS)[name]
    _check(name, spec, value)


def _check(name: str, spec: ParamSpec, value: Any) -> None:
    if spec.choices is not None:
        if value not in spec.choices:
            raise ParamError(name, f"must be one of {', '.join(spec.choices)}; got {value!r}")
        return
    if not math.isfinite(value):
        raise ParamError(name, f"must be finite, got {value!r}")
    if value < spec.lo or value > spec.hi or (spec.lo_open and value == spec.lo):
        raise ParamError(name, f"must be in {range_text(spec)}, got {value!r}")


def check_params(p: PlannerParams) -> None:
    """Every parameter within its declared range, and the relations between parameters:
    ParamError naming the first that fails."""
    values = vars(p)
    for name, lo, hi, lo_open in _NUMERIC:  # NaN fails both comparisons, inf the upper one
        v = values[name]
        if not (lo < v <= hi if lo_open else lo <= v <= hi):
            check_value(name, v)
    for name, choices in _CHOICES:
        if values[name] not in choices:
            check_value(name, values[name])
    if p.lc_duration_min_s > p.lc_duration_max_s:
        raise ParamError("lc_duration_min_s", "must not exceed lc_duration_max_s")
    if p.w_min > p.w_max:
        raise ParamError("w_min", "must not exceed w_max")
    if p.lr_m >= p.wheelbase_m:
        raise ParamError("lr_m", "must be shorter than wheelbase_m")
