task: dodge
env:
  low_level:
    core:
      scene:
        timestep: 0.004166666666666667
        iterations: 4
        ls_iterations: 4
        cone: elliptic
        floor_friction: 1.0
        kp:
        - 400.0
        - 200.0
        - 200.0
        - 500.0
        - 20.0
        kd:
        - 4.0
        - 4.0
        - 10.0
        - 20.0
        - 4.0
        ball:
          radius: 0.14
          mass: 0.6
          friction:
          - 0.8
          - 0.005
          - 0.0
          rgba:
          - 0.95
          - 0.95
          - 0.2
          - 1.0
          kinematic: true
          touch: geometry
        ball_park:
        - 20.0
        - 0.0
        with_ball: true
        plantar_linkage: lumped
        achilles_rod: distance
        loop_timeconst: 0.0084
        integrator: euler
        pelvis_floor: false
      ctrl_dt: 0.03333333333333333
    jump:
      ctrl_dt: 0.03333333333333333
      stand_height: 0.98
      crouch_height: 0.82
      takeoff_height: 0.98
      crouch_time: 0.3
      push_time: 0.2
      flight_time: 0.4
      absorb_time: 0.2
      recover_time: 0.45
      foot_peak: 0.4
      stance_half_width: 0.1
      landing_speed_fraction: 0.3
      foot_placement: 1.0
      launch: pendulum
      toe_feedforward: 1.0
      load_shift: 1.0
      landing_feedforward: 0.0
    reward:
      motor_pos: 0.3
      pelvis_height: 0.2
      pelvis_vel: 0.2
      pelvis_pos: 0.1
      orientation: 0.15
      feet_height: 0.3
      stance_width: 0.2
      flight: 0.5
      clearance: 1.0
      torque: -0.02
      action_rate: -0.02
      impact: -0.05
    randomization:
      enabled: true
      mass:
      - 0.8
      - 1.2
      friction:
      - 0.3
      - 3.0
      damping:
      - 0.7
      - 4.0
      stiffness:
      - 0.8
      - 1.2
      kp:
      - 0.7
      - 1.3
      kd:
      - 0.7
      - 1.3
    action_scale: 0.3
    command_range: 1.0
    stand_gap:
    - 1.0
    - 5.0
    zero_velocity_prob: 0.2
    push_force: 20.0
    push_prob: 0.01
    obs_noise: 0.01
    fall_height: 0.55
    start_mid_hop: 0.0
  low_level_policy: low_level_pendulum
  low_level_physics: trained
  ball_setup:
    distance:
    - 3.5
    - 10.0
    speed:
    - 1.75
    - 1.75
    speed_up_to_distance: false
    angle:
    - 0.0
    - 0.0
  adversary:
    a_max: 0.0
    speed_up: 0.0
    predict: 0.0
  fix_vy: true
  a_dist_scale: 10.0
  a_dist_min: 1.0
  squared_distance: false
  pass_margin: 0.5
  reward:
    agreement: 1.0
    alive: 0.0
    dodge: 33.0
    collision: 0.0
    hop_timing: 10.0
    a_dist_steady: 0.0
  end_after_pass: 0.5
  jump_threshold: 0.0
  hop_timing_width: 0.15
  ball_path_obs: true
  ball_obs_noise: 0.02
  action_delay: 0.2
ppo:
  num_timesteps: 60000000
  num_envs: 32768
  episode_length: 1000
  num_evals: 21
  num_eval_envs: 1024
  learning_rate: 0.0003
  entropy_cost: 0.01
  discounting: 0.97
  unroll_length: 20
  batch_size: 1024
  num_minibatches: 32
  num_updates_per_batch: 4
  normalize_observations: true
  update_normalizer: true
  warm_start_std: 0.0
  obs_clip: 5.0
  reward_scaling: 1.0
  clipping_epsilon: 0.2
  gae_lambda: 0.95
  max_grad_norm: 1.0
  init_noise_std: 1.0
  keep_checkpoints: 3
  save_env_state: false
  fresh_resets: true
  policy_hidden:
  - 128
  - 128
  value_hidden:
  - 256
  - 256
  max_devices_per_host: 0
  seed: 0
  run_evals: true
  eval_episode_length: 240
  compile_eval_early: true
stop:
  metric: dodged
  at_least: 0.995
  confirm: true
run_name: dodge_setup1_scratch
