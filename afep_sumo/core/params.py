"""Every coefficient and limit of the AFEP planner, with its default, in one place.

The scenario file's ``[planner]`` table overrides these by name; nothing else in the
package holds a planner constant. Units are in the field names or the comments.
Equation numbers follow the project's numbering of the paper (eqs. 1-25, see
``docs/paper_mapping.md``, which also holds the reading behind each group).
"""

from __future__ import annotations

from dataclasses import dataclass, fields


@dataclass(frozen=True)
class PlannerParams:
    # --- lane-keeping attraction U_a (eq. 9) -------------------------------------------
    alpha: float = 0.1  # strength of the goal term [-]
    goal_angle_deg: float = 360.0  # theta_goal: one lap, back at Exit 2 [deg]
    beta: float = 1.0  # strength of the reference-tracking term [-]
    w_lat: float = 0.25  # W entry for (d - d_lane)^2 [1/m^2]
    w_speed: float = 1.0  # W entry for (v - v_ref)^2 [s^2/m^2]
    w_heading: float = 10.0  # W entry for (heading error)^2 [1/rad^2]
    desired_speed_mps: float = 5.0  # the ego's desired speed v_des [m/s]
    lane_horizon_m: float = 60.0  # a lane's leader within this distance limits its v_ref [m]

    # --- front-vehicle repulsion U_b (eqs. 10-13) ----------------------------------------
    gamma0: float = 10.0  # baseline repulsion strength gamma_0 [-]
    gamma_alpha: float = 0.5  # alpha of eq. 12 (ego-speed weight) [-]
    gamma_beta: float = 0.5  # beta of eq. 12 (front-speed weight) [-]
    v_safe_mps: float = 5.0  # reference safe speed v_safe [m/s]
    sigma0_m: float = 10.0  # baseline spatial decay sigma_0 [m]
    sigma_lambda: float = 0.5  # lambda of eq. 13 [-]
    delta_theta_deg: float = 5.0  # angular safety threshold Delta-theta [deg]
    min_gap_angle_deg: float = 0.1  # floor of the angular gap in Delta-theta/gap [deg]

    # --- lane-change risk U_c (eq. 14) and feasibility Phi ------------------------------
    lambda_c: float = 1.0  # lane-change field strength lambda [-]
    xi_mps_per_rad: float = 20.0  # xi: converts angles to speeds [m/s/rad]
    min_denominator_mps: float = 0.1  # floor of the gap-growth denominator [m/s]
    phi_gain: float = 100.0  # growth of Phi per unit relative gap shortfall [-]
    gap_min_m: float = 2.0  # standstill gap s0 of the gap acceptance [m]
    lead_time_gap_s: float = 0.5  # required gap to the target-lane leader per ego speed [s]
    follow_time_gap_s: float = 1.0  # required gap to the target-lane follower per its speed [s]
    follow_safe_decel_mps2: float = 3.0  # follower braking assumed for closing speed [m/s^2]
    virtual_gap_m: float = 100.0  # a missing target-lane vehicle stands this far away [m]

    # --- lane-change trigger (eq. 24) ---------------------------------------------------
    u_b_threshold: float = 2.0  # eq. 24: the front vehicle presses when U_b exceeds this [-]
    u_c_threshold: float = 0.5  # eq. 24: the target lane is safe below this U_c (and Phi = 1)

    # --- vehicle and dynamics limits (eq. 18) ------------------------------------------
    wheelbase_m: float = 2.7  # kinematic bicycle wheelbase L [m]
    lr_m: float = 1.5  # centre of gravity to rear axle [m]
    g_mps2: float = 9.81  # gravitational acceleration g [m/s^2]
    a_y_max_g: float = 0.4  # |a_y| <= 0.4 g
    mu: float = 0.8  # road friction coefficient: |yaw rate| <= mu g / v_x
    beta_max_deg: float = 10.0  # |side slip| <= 10 deg
    delta_max_deg: float = 2.0  # |steering| <= 2 deg, on the reference below
    steer_reference: str = "road"  # "road": limit the manoeuvre steering; "absolute"
    accel_min_mps2: float = -4.0  # longitudinal limits of a plan [m/s^2]
    accel_max_mps2: float = 2.0  # hardest acceleration of a plan [m/s^2]
    max_speed_mps: float = 15.0  # speed bound of any plan [m/s]

    # --- lane-change trajectory (eqs. 15-17) and its decision variables -----------------
    lc_duration_min_s: float = 2.0  # shortest lane-change duration T [s]
    lc_duration_max_s: float = 30.0  # long: |manoeuvre steer| <= 2 deg needs ~37 m of travel
    # for 3 m (18 s at 2 m/s, 25 s at 1.5 m/s); the duration term of J keeps T short
    lc_end_speed_delta_mps: float = 3.0  # v_end in [v0 - delta, max(v0, v_des)]
    lc_speed_delay_max: float = 0.6  # upper bound of the speed-ramp delay r, in [0, 1) [-]
    plan_samples: int = 25  # time samples per candidate trajectory
    safety_gap_m: float = 2.0  # bumper gap kept to predicted neighbours along a plan [m]
    safety_time_gap_s: float = 0.5  # plus this time gap times the follower's speed [s]
    plan_gap_buffer_m: float = 0.3  # a new plan keeps this much more than safety_gap_m,
    plan_gap_growth_mps: float = 0.15  # and this much more per second into the plan, than
    # the re-check of a plan being followed asks for: slack for the predictions' errors
    # (a dawdling PV), so that small ones do not abort the change [m, m/s]
    follower_yield_decel_mps2: float = 1.0  # a faster follower is predicted to brake this
    # hard at most, down to the ego's speed (SUMO's followers brake for a vehicle entering
    # their lane); 0 = followers keep their speed [m/s^2]

    # --- IPSO (eqs. 19-23) ----------------------------------------------------------------
    kernel: str = "auto"  # IPSO implementation: "numba" (compiled), "numpy", "auto" = numba
    # when it imports (falls back to numpy with one warning)
    n_particles: int = 30  # IPSO swarm size
    n_iterations: int = 50  # IPSO iteration budget T of eq. 19
    w_max: float = 0.9  # eq. 19: inertia weight at the first iteration
    w_min: float = 0.4  # eq. 19: inertia weight at the last iteration
    c1_start: float = 2.5  # eq. 19: cognitive factor at the first iteration
    c1_end: float = 0.5  # eq. 19: cognitive factor at the last iteration
    c2_start: float = 0.5  # eq. 19: social factor at the first iteration
    c2_end: float = 2.5  # eq. 19: social factor at the last iteration
    v_clamp_frac: float = 0.2  # |particle velocity| <= this fraction of the bound range
    cost_w1: float = 1.0  # weight of J1 (terminal position)
    cost_w2: float = 1.0  # weight of J2 (lateral acceleration)
    cost_w3: float = 1.0  # weight of J3 (yaw rate)
    cost_w4: float = 1.0  # weight of J4 (side slip)
    cost_w5: float = 1.0  # weight of J5 (steering)
    cost_w_duration: float = 1.0  # weight of J6 = T / lc_duration_scale_s (brisk changes)
    lc_duration_scale_s: float = 2.0  # T that costs as much as one limit at its bound [s]
    cost_w_speed: float = 1.0  # weight of J7 = |v_end - v_ref| / max(v_ref, 1 m/s)
    penalty_scale: float = 100.0  # multiplies the adaptive penalty weights L_j
    early_stop_tol: float = 1e-6  # relative gbest improvement counted as no progress
    early_stop_patience: int = 10  # iterations without progress before stopping; 0 = never

    # --- closed-loop controller (issue 4) ---------------------------------------------
    replan_period_s: float = 0.5  # re-check an active lane change at this period [s]
    abort_duration_s: float = 3.0  # an aborted change returns to its lane in this time [s],
    abort_heading_max_deg: float = 8.0  # or longer, so the body turns at most this much
    # against the lane (a sharp turn at low speed swings the rear into the other lane)
    idm_time_gap_s: float = 1.5  # car following between lane changes (IDM) [s]
    idm_min_gap_m: float = 2.0  # IDM standstill gap s0 [m]
    idm_accel_mps2: float = 1.5  # IDM maximum acceleration a [m/s^2]
    idm_decel_mps2: float = 2.0  # IDM comfortable deceleration b [m/s^2]
    idm_delta: float = 4.0  # IDM acceleration exponent delta [-]
    jerk_max_mps3: float = 1.5  # lane keeping raises its acceleration at most this fast
    emergency_decel_mps2: float = 7.5  # hardest braking lane keeping may use [m/s^2]
    retry_after_fallback_s: float = 0.5  # after a fallback, the trigger may plan again [s]
    run_up_max_m: float = 25.0  # after a fallback behind a slower front vehicle, hold back
    # up to this much further from it, so the change can start at the target lane's speed
    # (the run-up, see afep.AfepController); 0 = off [m]
    run_up_decel_mps2: float = 1.0  # hardest braking used to open the run-up gap [m/s^2]

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))
