# Ball setup 3 with the ball-path observation (env.ball_path_obs: distance,
# closing speed and lateral offset of the ball in the frame of its path;
# beyond the report), over the pendulum π_L. Stage 3 of
# configs/dodge_clone_curriculum.yaml, which trains the shipped
# dodge_setup3 from a DAgger clone on it. The clone alone:
#   python -m cassie_mjx.learning.distill configs/dodge_setup3_ball_path.yaml --out runs/clone3 \
#       --side preferred --ramp 1.0 --envs 128 --iterations 8 --fit-steps 3000
base: dodge_setup3.yaml
run_name: dodge_setup3_ball_path
env:
  low_level_policy: low_level_pendulum
  ball_path_obs: true
