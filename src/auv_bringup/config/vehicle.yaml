# Diving model of the paper (section 4, eq. 14), state order [q, theta, w, z]:
#   q pitch rate (rad/s, body FRD, nose-up positive), theta pitch (rad, nose-up positive),
#   w heave velocity (m/s, body FRD, down positive), z depth (m, NED, down positive).
# MM * xdot = AA * x + BB * delta, delta = plane angle (rad).
# Units: the rows are the pitch-moment, theta-kinematics, heave-force and depth-kinematics
# equations in the paper's (normalised) force units; see docs/design.md ("The vehicle file").
forward_speed: 5.0          # U0, m/s
mass_matrix:
  - [721.9688, 0.0, 25.1773, 0.0]
  - [0.0, 1.0, 0.0, 0.0]
  - [25.1773, 0.0, 24.8805, 0.0]
  - [0.0, 0.0, 0.0, 1.0]
system_matrix:
  - [-761.2897, -20.8333, 254.8579, 0.0]
  - [1.0, 0.0, 0.0, 0.0]
  - [-348.9493, 0.0, -390.297, 0.0]
  - [0.0, -5.0, 1.0, 0.0]
input_matrix: [-472.6, 0.0, 0.0, 0.0]   # BB; M_delta = -472.6 (NOTES.md), Z_delta = 0
plane_limit: 0.4            # rad, physical deflection limit of the planes
plane_rate_limit: 1.0       # rad/s, physical slew-rate limit of the planes
