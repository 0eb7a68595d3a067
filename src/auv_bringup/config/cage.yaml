# Cage target: the recovery cage's motion (node `cage_target`, and the options of `auv cage`).
# [unit] and range of every parameter; the node's descriptors and make_motion() enforce them,
# and a bad value is rejected with the reason.  Depth is NED, positive down.  The motion is
# sampled at the absolute clock time in seconds (sim time: starts at 0).
cage_target:
  ros__parameters:
    motion: sine                      # fixed | step | sine | sea_state | replay
    depth: 10.0                       # [m] nominal (mean) cage depth, >= 0
    # --- sine: depth + heave_amplitude*sin(2*pi*t/heave_period)
    heave_amplitude: 1.0              # [m] >= 0
    heave_period: 8.0                 # [s] > 0
    # --- step: depth until step_time, then depth + step_size
    step_size: 1.0                    # [m] down positive
    step_time: 10.0                   # [s] clock time of the step (epoch seconds in real time!)
    # --- replay: CSV of time [s], depth [m] (header optional), cubic-spline interpolated
    replay_file: ""                   # path; required when motion is replay
    # --- sea_state: sea spectrum -> ship heave/pitch RAO -> crane tip -> tether -> cage
    sea_state: 4                      # North Atlantic SS 2..5 (Faltinsen 1990 Table 2.3); 0 = use Hs/T0 below
    significant_wave_height: 1.88     # [m] Hs, used when sea_state is 0, > 0
    modal_period: 8.8                 # [s] T0 (peak period), used when sea_state is 0, 2..30
    spectrum: ittc                    # ittc (Pierson-Moskowitz) | jonswap
    gamma: 3.3                        # [-] JONSWAP peak enhancement, 1..10 (unused for ittc)
    ship_speed: 0.0                   # [m/s] ship speed through the water, 0..15
    wave_heading: 180.0               # [deg] 180 head seas, 90 beam, 0 following
    lever_arm: -33.75                 # [m] crane/A-frame tip forward of midships: a stern A-frame (-0.45 L)
    ship_length: 75.0                 # [m] box-like hull (Jensen et al. 2004): length L, 10..400
    ship_beam: 17.0                   # [m] beam B, 2..80, > ship_draft
    ship_draft: 6.0                   # [m] draught T, 0.5..30
    block_coefficient: 0.7            # [-] Cb, 0.3..1
    tether_length: 10.0               # [m] cable from tip to cage, > 0
    tether_ea: 30000000.0             # [N] cable axial stiffness EA (26 mm steel wire rope), > 0
    cage_mass: 2000.0                 # [kg] cage mass in air, > 0
    cage_added_mass_coefficient: 0.5  # [-] heave added mass / cage mass, 0..10
    tether_damping_ratio: 0.05        # [-] damping ratio of the cable's axial mode, 0..2
    n_components: 300                 # [-] number of wave components, 16..5000
    seed: 0                           # [-] random seed of the wave frequencies and phases, >= 0
    # --- node
    publish_rate_hz: 100.0            # [Hz] real time only; in sim time one sample per /clock message
    time_origin: clock                # [-] motion time 0: clock (clock time 0; in phase across hosts) | start (first whole second of the node's clock: replay from the start)
    lookahead_steps: 1                # [-] sim time: 1 also sends the next step's sample ahead (lockstep speed), 0 off
