# Vehicle profile of the design settings: use with
#   auv launch -p depth_autopilot.autopilot_file:=config/autopilot_vehicle.yaml
# Differences from config/autopilot.yaml (the paper's design):
# * SMC poles keep the plant's fast -15.8 rad/s pole instead of moving it to -1.2: the
#   equivalent-control gains drop from k = (-139, -0.28, -157, 0) to (-0.37, -1.86, -0.10, 0),
#   so sensor noise no longer drives the plane and +-20 % model errors stay bounded;
#   boundary layer 0.2 (noise on sigma is amplified by eta/(phi*s'B));
# * w is not measured and the pitch-moment / heave-force disturbances are estimated
#   (Kalman filter), cancelled in both laws.
lq:
  rho: 400.0                # control weight in J = int(z^2 + rho*delta^2) dt
smc:
  poles: [[-0.8, 0.8], [-0.8, -0.8], [-15.8, 0.0], [0.0, 0.0]]   # [re, im] for place(A, B, poles)
  eta: 0.5                  # reaching gain eta (1/s, in sigma units); sigma_dot = -eta*sat(sigma/phi)
  boundary_layer: 0.2       # phi > 0, boundary-layer width of sat(sigma/phi), sigma units
feedforward:
  bandwidth: 2.0            # rad/s, natural frequency of the exact inverse's depth-error dynamics
  damping: 1.0              # damping ratio of the same
  plane_share: 1.0          # fraction of the plane limit (and rate limit) the feasible reference may use
  tracking_rho: 1000.0      # rho_m of the slow LQR keeping the feasible reference on the exact inverse
  accel_filter_tau: 0.05    # s, time constant of the cage-acceleration estimate (d/dt of heave rate)
  capture_time: 10.0        # s, on engagement the reference blends from the vehicle's depth to the cage (0: off)
estimator:                  # Kalman filter on the diving model (auv_controllers/estimator.py, README "Running on your vehicle")
  measured_states: [q, theta, z]      # w is not measured: the filter supplies it
  disturbances: [pitch_moment, heave_force]   # estimated and cancelled
  noise_std: [0.002, 0.002, 0.02, 0.02]   # sensor white noise std of q [rad/s], theta [rad], w [m/s], z [m]
  process_noise: [0.01, 0.05]         # model-error density of qdot [rad/s^2*sqrt(s)], wdot [m/s^2*sqrt(s)]
  disturbance_walk: [50.0, 50.0]      # random walk of [pitch_moment, heave_force], plant units per sqrt(s)
  disturbance_limit: [150.0, 150.0]   # |estimate| clamp of [pitch_moment, heave_force], plant units
internal_model:             # resonator on the depth error at the cage's heave period (auv_controllers/internal_model.py)
  period: 0.0               # s, the cage heave period (ship heave at encounter); 0: off (node parameter internal_model_period).
                            # On (with estimator.process_noise [0.003, 0.015] and disturbance_walk [10, 10]) it keeps
                            # tracking within ~2x of nominal under +-20 % model error when the cage motion is within the
                            # plane's authority; beyond it (README "Internal model") the LQ servo can limit-cycle.
  damping: 0.05             # zeta_r in (0, 1): small = high gain at the period, larger = forgiving of a wrong period
  weight: 30.0              # q_r, LQ weight of the resonator state relative to the depth error
