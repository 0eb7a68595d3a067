# The paper's exact design (a named profile): what `auv design` prints with no arguments and
# what the paper-reproduction tests use. All four states measured, no disturbance estimate,
# SMC poles of the paper (gains -139 / -157: they amplify sensor noise). The default design,
# config/autopilot.yaml, is the one for a vehicle; run this one with
#   auv launch -p depth_autopilot.autopilot_file:=$PWD/config/autopilot_paper.yaml
lq:
  rho: 400.0                # control weight in J = int(z^2 + rho*delta^2) dt
smc:
  poles: [[-1.2, 1.2], [-1.2, -1.2], [-1.2, 0.0], [0.0, 0.0]]   # [re, im] for place(A, B, poles)
  eta: 0.5                  # reaching gain eta (1/s, in sigma units); sigma_dot = -eta*sat(sigma/phi)
  boundary_layer: 0.05      # phi > 0, boundary-layer width of sat(sigma/phi), sigma units
feedforward:
  bandwidth: 2.0            # rad/s, natural frequency of the exact inverse's depth-error dynamics
  damping: 1.0              # damping ratio of the same
  plane_share: 1.0          # fraction of the plane limit (and rate limit) the feasible reference may use
  tracking_rho: 1000.0      # rho_m of the slow LQR keeping the feasible reference on the exact inverse
  accel_filter_tau: 0.05    # s: the cage's acceleration is the slope of a quadratic fit of its heave rate over 4x this
  capture_time: 10.0        # s, on engagement the reference blends from the vehicle's depth to the cage (0: off)
estimator:                  # Kalman filter on the diving model (auv_controllers/estimator.py, docs/vehicle.md)
  # Off with all four states measured and no disturbance (the paper's laws on the raw measurement).
  measured_states: [q, theta, w, z]   # names from [q, theta, w, z]; z required (vehicle: [q, theta, z])
  disturbances: []                    # estimated and cancelled: pitch_moment, heave_force (vehicle: both)
  noise_std: [0.002, 0.002, 0.02, 0.02]   # sensor white noise std of q [rad/s], theta [rad], w [m/s], z [m]
  process_noise: [0.01, 0.05]         # model-error density of qdot [rad/s^2*sqrt(s)], wdot [m/s^2*sqrt(s)]
  disturbance_walk: [50.0, 50.0]      # random walk of [pitch_moment, heave_force], plant units per sqrt(s)
  disturbance_limit: [150.0, 150.0]   # |estimate| clamp of [pitch_moment, heave_force], plant units
cage:                       # how cage samples become the reference (auv_controllers/cage_predictor.py)
  estimator: predictor      # predictor (default: sparse, late, noisy, out-of-order samples) | latest
  measured: [depth, rate]   # [depth, rate] or [depth]: use the cage's heave rate or not
  depth_noise: 0.05         # m, cage depth noise allowed for (the 'locked' test: innovations <= 3x + 1 cm)
