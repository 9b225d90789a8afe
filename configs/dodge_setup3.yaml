# Ball setup 3 (PAPER.md): r_0 ~ U[3.5, 10] m, direction phi ~ U[0, 2 pi],
# speed ~ U[1.75, r_0] m/s aimed at Cassie; π_H commands v_x and v_y. π_L and recipe: setup 1's.
base: dodge_setup1.yaml
run_name: dodge_setup3
env:
  ball_setup: {speed: [1.75, 10.0], speed_up_to_distance: true, angle: [0.0, 6.283185307179586]}
  fix_vy: false
ppo:
  num_timesteps: 60_000_000
