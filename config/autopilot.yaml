# Controller design settings (auv design / auv sim / depth_autopilot).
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
  accel_filter_tau: 0.05    # s, time constant of the cage-acceleration estimate (d/dt of heave rate)
