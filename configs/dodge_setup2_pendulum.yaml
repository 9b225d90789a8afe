# Ball setup 2 over the pendulum π_L, as configs/dodge_setup1_pendulum.yaml
# (from which it takes everything but the ball's speed, ~ U[1.75, 10] m/s).
base: dodge_setup1_pendulum.yaml
run_name: dodge_setup2_pendulum
env:
  ball_setup: {speed: [1.75, 10.0]}
