# Ball setup 1 over the pendulum π_L (shipped:low_level_pendulum, sessions 33 and 36),
# with the ball-path observation, as configs/dodge_setup3_pendulum.yaml.
# v_y stays fixed to 0, so Cassie hops over the ball; the scripted π_H does
# that with a hop toward the ball (eval_dodge.SETUP12_TOWARD; in place, the
# pendulum π_L's soles come down on the ball: docs/high_level.md, session 36).
# The clone that ships as dodge_setup1_pendulum_clone was fitted on it:
#   python -m cassie_mjx.distill configs/dodge_setup1_pendulum.yaml --out runs/clone1 \
#       --toward 0.5 --ramp 1.0 --envs 128 --iterations 8 --fit-steps 3000
base: dodge_setup1.yaml
run_name: dodge_setup1_pendulum
env:
  low_level_policy: shipped:low_level_pendulum
  ball_path_obs: true
