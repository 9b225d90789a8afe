# π_H for ball setup 1, learned from a random initialisation with Brax PPO:
# no scripted controller, clone or teacher anywhere in training. Domain
# randomisation is on: π_L's model ranges, sensor noise and pushes
# (env.low_level), plus noise on the observed ball and a one-control-step
# action delay in a share of the episodes (env.ball_obs_noise,
# env.action_delay). Sized for one GPU (32768 envs):
#   python train.py configs/dodge_setup1_scratch.yaml
# configs/dodge_scratch_curriculum.yaml trains this, then setups 2 and 3, in one command.
base: dodge_setup1_ball_path.yaml   # π_L low_level_pendulum, the ball-path observation
run_name: dodge_setup1_scratch
env:
  ball_obs_noise: 0.02   # m and m/s, on the ball's position and velocity
  action_delay: 0.2      # share of episodes whose π_H actions act one control step late
ppo:
  num_envs: 32768
  batch_size: 1024
  num_minibatches: 32
  num_timesteps: 60_000_000
  num_evals: 21
  fresh_resets: true     # a new ball (and model) for every episode
  # A deterministic evaluation (1024 episodes on randomised models) after
  # every epoch: the curves in docs/ and the stop rule read it.
  run_evals: true
