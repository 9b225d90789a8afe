# π_H against an adversarial ball, learned from a random initialisation with
# the from-scratch recipe of configs/dodge_setup3_scratch.yaml (setup 3's
# balls from every direction; π_H commands v_x and v_y). Each control step,
# until it has passed, the ball turns toward the pelvis with a lateral
# acceleration of at most env.adversary.a_max (cassie_mjx/tasks/dodge/env.py,
# Adversary). 4 m/s^2 is the starting point of the a_max sweep in
# docs/dodging.md ("The adversarial ball"):
#   python train.py configs/dodge_adversarial_scratch.yaml
base: dodge_setup3_scratch.yaml
run_name: dodge_adversarial_scratch
env:
  adversary: {a_max: 4.0, speed_up: 0.0, predict: 0.0}
