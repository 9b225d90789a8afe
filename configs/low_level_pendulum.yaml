# π_L at full scale (one GPU): standing + hopping with commanded (vx, vy) on
# the pendulum reference. The hop's horizontal motion is a linear inverted
# pendulum over planted feet, with the centre of pressure inside the sole up
# to 1 m/s (docs/low_level.md, "Dynamics of the horizontal motion"). It
# trains the shipped low_level_pendulum (cassie_mjx/assets/policies/):
#   python train.py configs/low_level_pendulum.yaml   (resume: --resume runs/<dir>)
#   (from the shipped parameters: --init-from low_level_pendulum)
task: low_level
run_name: low_level_pendulum
env:
  action_scale: 0.3         # the defaults, spelled out: the dodging env's
  command_range: 1.0        # low level must use the same (checked on load)
  stand_gap: [1.0, 5.0]
  push_force: 20.0
  start_mid_hop: 0.3        # 30 % of training episodes start mid-hop on the reference
  jump:
    launch: pendulum
    foot_placement: 1.0     # the legs lean so that the stance feet stay planted
    recover_time: 0.45      # brakes with the centre of pressure inside the sole at 1 m/s
    toe_feedforward: 1.0    # the toe torque that holds the centre of pressure there (up to
                            # 28 N m a foot at 1 m/s; the residual alone reaches 6 N m)
    load_shift: 1.0         # the legs' thrust that moves the load to the trailing foot
                            # sideways (up to 97 N m a knee at 1 m/s)
    landing_feedforward: 0.0  # both at launch only: a π_L lands 85 % of 48 moving hops
                            # so, 73 % with them at landing too (docs/low_level.md)
  reward:
    pelvis_vel: 0.6         # pelvis-velocity tracking, 3x the default (tasks.low_level.env.RewardScales)
  core:
    scene:
      cone: elliptic        # pyramidal cones soften the floor as the randomised
                            # friction rises (docs/model.md, "Friction cones")
      ls_iterations: 4      # the same steps as 6, bit for bit on the CPU, and
                            # 5 % faster on an H200 (docs/performance.md)
      with_ball: false      # π_L never sees the ball; leaving it out of the model
                            # saves 6 of 38 degrees of freedom in every step
                            # (docs/performance.md, "A scene without the ball")
      pelvis_floor: false   # the floor-pelvis pair only holds up a fallen robot, after
                            # the episode's end: one contact less, 7 % faster on the CPU
                            # (scene.SceneConfig.pelvis_floor, docs/performance.md)
      preset: reduced       # the reduced model at timestep 1/240 s (scene.REDUCED):
                            # 22 instead of 32 degrees of freedom, nearer a
                            # stiff-rod Cassie than the full model, and 8 physics
                            # steps a control period instead of 16 (docs/model.md,
                            # "A reduced model", "A larger timestep")
ppo:
  num_timesteps: 200_000_000
  num_envs: 8192
  episode_length: 600
  num_evals: 51          # one checkpoint every ~4.1 M steps
  run_evals: false       # log training episodes instead of separate eval rollouts
  save_env_state: false  # ~0.8 GB of env states an epoch at 8192 envs (resumes keep the optimiser)
  num_eval_envs: 1024
  learning_rate: 3.0e-4
  entropy_cost: 5.0e-3
  init_noise_std: 0.5
  discounting: 0.97
  unroll_length: 20
  batch_size: 256
  num_minibatches: 32
  num_updates_per_batch: 4
  reward_scaling: 1.0
  policy_hidden: [256, 256, 128]
  value_hidden: [256, 256, 256]
