# Simulated vehicle (auv_dynamics plant). Units: SI, rad.
auv_plant:
  ros__parameters:
    vehicle_file: ""          # empty: config/vehicle.yaml
    rate_hz: 100.0            # Hz, integration and odometry rate
    initial_depth: 0.0        # m, down positive
    initial_pitch: 0.0        # rad, nose-up positive
    model: linear             # linear (exact ZOH) | nonlinear (RK4 with sin/cos terms)
    noise_std_q: 0.0          # rad/s, white measurement noise on the pitch rate
    noise_std_theta: 0.0      # rad
    noise_std_w: 0.0          # m/s
    noise_std_z: 0.0          # m
    noise_seed: 0
    heave_force: 0.0          # residual buoyancy, heave-row force units, down positive
    pitch_moment: 0.0         # trim moment, pitch-row units, nose-up positive
    truth_log: ""             # CSV of the true state per step (empty: none)
