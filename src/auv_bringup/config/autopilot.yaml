# Controller design settings (auv design --autopilot / auv sim / depth_autopilot): the default,
# the design a real vehicle needs. config/autopilot_paper.yaml is the paper's exact design
# (what `auv design` prints with no arguments, and what the paper-reproduction tests use).
# Differences from the paper's design:
# * SMC poles keep the plant's fast -15.8 rad/s pole instead of moving it to -1.2: the
#   equivalent-control gains drop from k = (-139, -0.28, -157, 0) to (-0.37, -1.86, -0.10, 0),
#   so sensor noise no longer drives the plane and +-20 % model errors stay bounded;
#   boundary layer 0.4 (noise on sigma is amplified by eta/(phi*s'B));
# * w is not measured and the pitch-moment / heave-force disturbances are estimated
#   (Kalman filter, tuned to trust the model: process noise [0.003, 0.015], walk [10, 10]),
#   cancelled in both laws (a vehicle's trim and buoyancy are rejected);
# * the internal model is on, tuned to the heave period estimated from the cage
#   (period: auto): under +-20 % model error the tracking stays within ~2x of nominal on a
#   periodic cage within the plane's authority (docs/vehicle.md).
lq:
  rho: 400.0                # control weight in J = int(z^2 + rho*delta^2) dt
smc:
  poles: [[-0.8, 0.8], [-0.8, -0.8], [-15.8, 0.0], [0.0, 0.0]]   # [re, im] for place(A, B, poles)
  eta: 0.5                  # reaching gain eta (1/s, in sigma units); sigma_dot = -eta*sat(sigma/phi)
  boundary_layer: 0.4       # phi > 0, boundary-layer width of sat(sigma/phi), sigma units
feedforward:
  bandwidth: 2.0            # rad/s, natural frequency of the exact inverse's depth-error dynamics
  damping: 1.0              # damping ratio of the same
  plane_share: 1.0          # fraction of the plane limit (and rate limit) the feasible reference may use
  tracking_rho: 1000.0      # rho_m of the slow LQR keeping the feasible reference on the exact inverse
  accel_filter_tau: 0.05    # s: the cage's acceleration is the slope of a quadratic fit of its heave rate over 4x this
  capture_time: 10.0        # s, on engagement the reference blends from the vehicle's depth to the cage (0: off)
  authority_governor: smc   # off | smc | always: shrink the reference's plane budget while the command sits at the limit (governor.py)
estimator:                  # Kalman filter on the diving model (auv_controllers/estimator.py, docs/vehicle.md)
  measured_states: [q, theta, z]      # w is not measured: the filter supplies it
  disturbances: [pitch_moment, heave_force]   # estimated and cancelled
  noise_std: [0.002, 0.002, 0.02, 0.02]   # sensor white noise std of q [rad/s], theta [rad], w [m/s], z [m]
  process_noise: [0.003, 0.015]       # model-error density of qdot [rad/s^2*sqrt(s)], wdot [m/s^2*sqrt(s)]
  disturbance_walk: [10.0, 10.0]      # random walk of [pitch_moment, heave_force], plant units per sqrt(s)
  disturbance_limit: [150.0, 150.0]   # |estimate| clamp of [pitch_moment, heave_force], plant units
internal_model:             # resonator on the depth error at the cage's heave period (auv_controllers/internal_model.py)
  period: auto              # auto: the period estimated online from the cage (auv_controllers/heave_period.py; only a
                            # periodic cage engages it, a sea-state cage does not); a number: that period, s; 0: off.
                            # Dropped for 120 s whenever the plane was limited > 25 % of the recent time (a cage beyond
                            # the plane's authority, where the augmented gain would limit-cycle).
  damping: 0.005            # zeta_r in (0, 1): small = deep notch at the period (auto keeps the period right)
  weight: 10.0              # q_r, LQ weight of the resonator state relative to the depth error
cage:                       # how cage samples become the reference (auv_controllers/cage_predictor.py)
  estimator: predictor      # predictor (default: sparse, late, noisy, out-of-order samples) | latest
  measured: [depth, rate]   # [depth, rate] or [depth]: use the cage's heave rate or not
  depth_noise: 0.05         # m, cage depth noise allowed for (the 'locked' test: innovations <= 3x + 1 cm)
mpc:                        # mode: mpc, the constrained plane planner (auv_controllers/mpc.py, docs/design.md "MPC")
  horizon: 10.0             # s planned ahead on the cage predictor's preview (8 s or more reach the bound of a 6-8 s heave)
  knot_step: 0.1            # s between the plan's knots after this step (plane piecewise linear: the rate limit is exact)
  plane_weight: 0.000001    # w_delta, m^2/rad^2: weight of delta^2 against the depth error^2
  rate_weight: 0.000001     # w_r, m^2 s^2/rad^2: weight of (d delta/dt)^2 against the depth error^2
  max_iter: 200             # OSQP iterations per solve; a solve that hits it falls back to the last plan
  time_limit: 0.005         # s, OSQP wall-time limit per solve (0: none); a late solve falls back to the last plan
  eps: 0.0001               # OSQP absolute and relative tolerance
  gain_time: 20.0           # s, memory of the plane-effectiveness fit from the disturbance estimate (0: off; docs/design.md "MPC")
