# Ball setup 1 (PAPER.md): ball on the +x axis at r_0 ~ U[3.5, 10] m,
# rolling at Cassie at 1.75 m/s; v_y fixed to 0. π_H sees the report's
# observation; Brax PPO from a random initialisation. With
# dodge_setup2.yaml and dodge_setup3.yaml it is the report's baseline
# recipe (configs/dodge_report_curriculum.yaml), and every dodging config
# starts from this file (`base:`) and states only what differs. eval.py
# evaluates a π_H policy folder on these three files' balls.
task: dodge
run_name: dodge_setup1
env:
  low_level_policy: low_level_pendulum   # the shipped π_L (cassie_mjx/assets/policies/manifest.yaml)
  ball_setup: {distance: [3.5, 10.0], speed: [1.75, 1.75], angle: [0.0, 0.0]}
  fix_vy: true
  # The report's ball keeps its speed ("constant speed"; MuJoCo's default
  # contact has no rolling resistance): the scene's ball minus its rolling
  # friction. With the scene's 0.002 m a ball from 10 m arrives at 1.3 m/s,
  # too slow for π_L's hop in place to clear (docs/dodging.md, "The scene
  # and π_L inside the step").
  # kinematic: the ball is a mocap body moved at that constant speed, which
  # takes its 6 degrees of freedom and its floor contact out of every
  # physics step; MJX still detects its touches (docs/model.md, "A
  # kinematic ball"; false: the free, rolling ball).
  # touch: geometry finds its touches of Cassie in closed form instead of
  # through 9 contact pairs, which leave every physics step's collision and
  # solver: π_H's env step 1.5x as fast on the 2-core CPU, the same touches
  # (ball.BallConfig.touch; docs/model.md, "Touches by geometry").
  low_level:
    core: {scene: {ball: {friction: [0.8, 0.005, 0.0], kinematic: true, touch: geometry},
                   # no floor-pelvis pair: it only holds up a robot that has fallen,
                   # after the episode's end (scene.SceneConfig.pelvis_floor)
                   pelvis_floor: false}}
  # Beyond the report's reward (docs/dodging.md, "Reward"): the recipe the
  # shipped π_H policies were trained with. Set reward.hop_timing,
  # reward.dodge and end_after_pass to 0 for the report's reward and episodes.
  reward:
    hop_timing: 10.0      # a bonus for a hop timed to have the ball under the soles at mid-flight
    dodge: 33.0           # once, when the ball has passed untouched (~ 1 / (1 - discounting))
  hop_timing_width: 0.15  # s, the width of the hop_timing term's kernel
  end_after_pass: 0.5     # s after a pass, the episode ends
ppo:
  obs_clip: 5.0          # normalised observations clipped to [-5, 5] (docs/training.md, "PPO")
  num_timesteps: 30_000_000
  num_envs: 8192
  episode_length: 1000
  num_evals: 21          # a checkpoint (and a stop check) every 1/20 of the budget
  run_evals: false       # training-episode metrics: no 1000-step evaluation rollouts
  save_env_state: false  # ~0.8 GB of env states an epoch at 8192 envs (resumes keep the optimiser)
  num_eval_envs: 1024
  # Evaluations (a stop's confirmation) run 8 s: the slowest ball, 10 m at
  # 1.75 m/s, is 0.5 m past Cassie after 6.0 s and its episode over 0.5 s
  # later (tests/test_curriculum.py checks this against every setup config).
  eval_episode_length: 240
  learning_rate: 3.0e-4
  entropy_cost: 1.0e-2
  discounting: 0.97
  unroll_length: 20
  batch_size: 256
  num_minibatches: 32
  num_updates_per_batch: 4
  policy_hidden: [128, 128]
  value_hidden: [256, 256]
