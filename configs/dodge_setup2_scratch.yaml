# π_H for ball setup 2 (speed ~ U[1.75, 10] m/s), learned from a random
# initialisation as configs/dodge_setup1_scratch.yaml, over the quicker-hop
# π_L (low_level_pendulum_fast: the soles leave the floor 0.37 s after
# the command instead of 0.5 s, so balls arriving within 0.6 s can pass under).
#   python train.py configs/dodge_setup2_scratch.yaml
base: dodge_setup1_scratch.yaml
run_name: dodge_setup2_scratch
env:
  ball_setup: {speed: [1.75, 10.0]}
  low_level_policy: low_level_pendulum_fast
ppo:
  num_timesteps: 40_000_000
