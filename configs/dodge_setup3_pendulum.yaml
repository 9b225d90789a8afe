# Ball setup 3 over the pendulum π_L (shipped:low_level_pendulum, sessions 33 and 36),
# with the ball-path observation (env.ball_path_obs: distance, closing speed
# and lateral offset of the ball in the frame of its path; beyond the report).
# The setup-3 clone that ships as dodge_setup3_pendulum_clone was fitted on it:
#   python -m cassie_mjx.distill configs/dodge_setup3_pendulum.yaml --out runs/clone3 \
#       --side preferred --ramp 1.0 --envs 128 --iterations 8 --fit-steps 3000
# and PPO fine-tunes it (only at CPU scale so far, session 35: no gain; the
# normaliser held as session 14 found setup-3 PPO needs) with
#   python train.py configs/dodge_setup3_pendulum.yaml --init-from runs/clone3 --set ppo.update_normalizer=false
base: dodge_setup3.yaml
run_name: dodge_setup3_pendulum
env:
  low_level_policy: shipped:low_level_pendulum
  ball_path_obs: true
