# Ball setup 2 (speed ~ U[1.75, 10] m/s) with the ball-path observation, as
# configs/dodge_setup1_ball_path.yaml, over the quicker-hop π_L
# low_level_pendulum_fast: its soles leave the floor 0.37 s after the
# command instead of 0.5 s, so that balls arriving within 0.6 s can pass
# under them (docs/dodging.md, "Ball setups"). Stage 2 of
# configs/dodge_clone_curriculum.yaml, which trains the shipped
# dodge_setup2 on it.
base: dodge_setup1_ball_path.yaml
run_name: dodge_setup2_ball_path_fast
env:
  ball_setup: {speed: [1.75, 10.0]}
  low_level_policy: low_level_pendulum_fast
