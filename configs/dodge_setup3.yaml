# Ball setup 3 (PAPER.md): r_0 ~ U[3.5, 10] m, direction phi ~ U[0, 2 pi],
# speed ~ U[1.75, r_0] m/s aimed at Cassie; π_H commands v_x and v_y.
task: dodge
run_name: dodge_setup3
env:
  ball_setup: {distance: [3.5, 10.0], speed: [1.75, 10.0], speed_up_to_distance: true,
               angle: [0.0, 6.283185307179586]}
  fix_vy: false
  # The report's ball keeps its speed ("constant speed"; MuJoCo's default
  # contact has no rolling resistance): the scene's ball minus its rolling
  # friction. With the scene's 0.002 m a ball from 10 m arrives at 1.3 m/s,
  # too slow for π_L's hop in place to clear (docs/high_level.md, session 10).
  low_level:
    core: {scene: {ball: {friction: [0.8, 0.005, 0.0]}}}
ppo:
  obs_clip: 5.0          # normalised observations clipped to [-5, 5] (docs/high_level.md)
  num_timesteps: 60_000_000
  num_envs: 8192
  episode_length: 1000
  num_evals: 21          # a checkpoint (and a stop check) every 1/20 of the budget
  run_evals: false       # training-episode metrics: no 1000-step evaluation rollouts
  save_env_state: false  # ~0.8 GB of env states an epoch at 8192 envs (resumes keep the optimiser)
  num_eval_envs: 1024
  learning_rate: 3.0e-4
  entropy_cost: 1.0e-2
  discounting: 0.97
  unroll_length: 20
  batch_size: 256
  num_minibatches: 32
  num_updates_per_batch: 4
  policy_hidden: [128, 128]
  value_hidden: [256, 256]
