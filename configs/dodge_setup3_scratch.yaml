# π_H for ball setup 3 (direction ~ U[0, 2 pi], speed ~ U[1.75, r_0] m/s;
# π_H commands v_x and v_y), learned from a random initialisation as
# configs/dodge_setup1_scratch.yaml (its π_L: low_level_pendulum).
#   python train.py configs/dodge_setup3_scratch.yaml
base: dodge_setup1_scratch.yaml
run_name: dodge_setup3_scratch
env:
  ball_setup: {speed: [1.75, 10.0], speed_up_to_distance: true, angle: [0.0, 6.283185307179586]}
  fix_vy: false
ppo:
  num_timesteps: 40_000_000
