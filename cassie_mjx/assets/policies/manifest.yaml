# The policies that ship with cassie-mjx: one folder each beside this file
# (network.json, params.msgpack, task.yaml, README.md), named by its key.
# cassie_mjx.shipped reads this file; the code takes its defaults from it
# (the π_L of a dodging config that names none, the π_H of each setup, the
# scripted baseline beside it). train.py, eval.py and configs name a shipped
# policy by its key (`python eval.py dodge_setup3`, `--low-level
# low_level_pendulum`, `env.low_level_policy: low_level_pendulum`);
# `shipped:<key>` is accepted as the same name.
#
# Keys of an entry:
#   role       low_level: a π_L, which stands and hops at a commanded (v_x, v_y);
#              high_level: a π_H, which decides when and how to hop to dodge the ball
#   setup      (high_level) the ball setup it dodges; one π_H per setup
#   low_level  (high_level) the π_L it runs over, as its task.yaml names it
#   teacher    (high_level) the options of the scripted π_H it was cloned from
#              (tasks.dodge.evaluate.scripted_policy); eval.py's scripted baseline uses
#              them over a shipped π_L
#   config     the config that trains it (stage: its stage of that curriculum)
#   train      the command that trains it (one GPU)
#   evaluate   the command that measures its figure (on a GPU: 1000 episodes)
#   figure     its headline figure; device: the card that measured it
#   record     the measurement the figure comes from
default_low_level: low_level_pendulum
policies:
  low_level_pendulum:
    role: low_level
    summary: >-
      π_L whose hop moves the pelvis as an inverted pendulum over planted feet;
      follows the commanded hop velocity
    config: configs/low_level_pendulum.yaml
    train: python train.py configs/low_level_pendulum.yaml
    evaluate: python eval.py low_level_pendulum
    figure: >-
      1000 episodes (seed 0, domain randomisation and pushes on): stands 10 s in 100 %,
      lands 99.8 % of its hops, five hops in a row in 99.8 %, sole clearance 0.374 m,
      velocity error 0.246 m/s
    device: one NVIDIA H100
    record: docs/results/low_level/eval_pendulum_1000ep_h100.json
  low_level_pendulum_fast:
    role: low_level
    summary: >-
      low_level_pendulum's hop with a shallower, shorter crouch and push-off: the soles
      leave the floor 0.37 s after the command instead of 0.5 s (setup 2's early balls)
    config: configs/low_level_pendulum_fast.yaml
    train: python train.py configs/low_level_pendulum_fast.yaml --init-from low_level_pendulum
    evaluate: python eval.py low_level_pendulum_fast
    figure: >-
      1000 episodes (seed 0, domain randomisation and pushes on): stands 10 s in 100 %,
      lands 100 % of its hops, five hops in a row in 99.8 %, sole clearance 0.354 m,
      velocity error 0.289 m/s
    device: one NVIDIA H200
    record: docs/results/low_level/eval_pendulum_fast_1000ep_h200.json
  dodge_setup1:
    role: high_level
    setup: 1
    low_level: low_level_pendulum
    teacher: {toward: 0.5}
    summary: >-
      π_H for ball setup 1 (1.75 m/s along the x axis, v_y fixed to 0): hops over the
      ball, toward it; Brax PPO fine-tuned from a DAgger clone of the scripted π_H
    config: configs/dodge_clone_curriculum.yaml
    stage: 1
    train: python train.py configs/dodge_clone_curriculum.yaml
    evaluate: python eval.py dodge_setup1
    figure: >-
      1000 held-out balls (seed 0, 1000-step episodes, nominal model): 100.0 % dodged,
      no falls, mean return 997.7 of 1000
    device: one NVIDIA H200
    record: docs/results/dodging/shipped_setup1_nominal_1000x1000_h200.json
  dodge_setup2:
    role: high_level
    setup: 2
    low_level: low_level_pendulum_fast
    teacher: {toward: 0.5}
    summary: >-
      π_H for ball setup 2 (1.75-10 m/s along the x axis, v_y fixed to 0): hops over the
      ball, toward it; Brax PPO fine-tuned from a DAgger clone of the scripted π_H
    config: configs/dodge_clone_curriculum.yaml
    stage: 2
    train: python train.py configs/dodge_clone_curriculum.yaml
    evaluate: python eval.py dodge_setup2
    figure: >-
      1000 held-out balls (seed 0, 1000-step episodes, nominal model): 95.7 % dodged,
      4.3 % collisions, no falls, mean return 955.8 of 1000
    device: one NVIDIA H200
    record: docs/results/dodging/shipped_setup2_nominal_1000x1000_h200.json
  dodge_setup3:
    role: high_level
    setup: 3
    low_level: low_level_pendulum
    teacher: {side: preferred}
    summary: >-
      π_H for ball setup 3 (from any direction at 1.75 up to r_0 m/s; π_H
      commands v_x and v_y): hops to the side of the ball's path that suits π_L;
      Brax PPO fine-tuned from a DAgger clone of the scripted π_H
    config: configs/dodge_clone_curriculum.yaml
    stage: 3
    train: python train.py configs/dodge_clone_curriculum.yaml
    evaluate: python eval.py dodge_setup3
    figure: >-
      1000 held-out balls (seed 0, 1000-step episodes, nominal model): 98.0 % dodged,
      2.0 % collisions, no falls, mean return 979.1 of 1000
    device: one NVIDIA H200
    record: docs/results/dodging/shipped_setup3_nominal_1000x1000_h200.json
