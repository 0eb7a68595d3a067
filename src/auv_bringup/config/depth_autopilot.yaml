# Depth autopilot (auv_controllers depth_autopilot). Units: SI, rad.
depth_autopilot:
  ros__parameters:
    vehicle_file: ""            # empty: config/vehicle.yaml
    autopilot_file: ""          # empty: config/autopilot.yaml (LQ / SMC / feedforward design)
    mode: lq_servo              # lq_servo | smc (switchable at run time, bumpless)
    feedforward: true           # false: the paper's laws exactly
    depth_offset: 0.0           # m, track cage depth + offset (negative: above the cage)
    plane_limit: 0.4            # rad, command limit (never above the vehicle file's)
    odometry_reliability: reliable   # reliable | best_effort (for a best-effort vehicle driver)
    cage_reliability: reliable       # reliable | best_effort (a cage across a link: docs/deployment.md)
    input_timeout: 0.5          # s without odometry before the failsafe
    failsafe: neutral           # neutral (0 rad) | surface (surface_plane_angle)
    surface_plane_angle: -0.2   # rad, nose-up plane (M_delta < 0: negative plane pitches up)
    reference_timeout: 2.0      # s without a cage sample before holding
    capture_tolerance: 0.10     # m: capture go/no-go, largest |depth - reference|
    capture_rate_tolerance: 0.10  # m/s: capture go/no-go, largest |depth rate - reference rate|
    capture_hold: 10.0          # s: how long both must hold (plane off its limit, cage locked, fresh)
    reference_loss: hold        # hold (last cage depth) | standoff (standoff_depth)
    standoff_depth: 5.0         # m
    depth_envelope_min: -5.0    # m, odometry outside [min, max] is rejected
    depth_envelope_max: 1000.0  # m
    max_pitch: 1.0471975511965976   # rad (60 deg), larger |pitch| is rejected
