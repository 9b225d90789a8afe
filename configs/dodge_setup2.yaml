# Ball setup 2 (PAPER.md): as setup 1 (its π_L and recipe) with speed ~ U[1.75, 10] m/s; v_y fixed to 0.
base: dodge_setup1.yaml
run_name: dodge_setup2
env:
  ball_setup: {speed: [1.75, 10.0]}
