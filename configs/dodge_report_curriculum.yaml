# The report's baseline recipe on one GPU: Brax PPO from a random
# initialisation on setup 1, then setup 2 warm-started from setup 1, then
# setup 3 from setup 2, with the report's observation, over the shipped π_L
# low_level_pendulum (dodge_setup1.yaml). Each stage ends at its step budget
# (ppo.num_timesteps of its config) or as soon as its dodge rate reaches the
# target (each stage checks its training episodes once per epoch; once they
# reach it, a deterministic evaluation of that checkpoint must reach it too:
# stop.confirm, docs/training.md, "Curricula").
#   python train.py configs/dodge_report_curriculum.yaml      (resume: --resume runs/<dir>)
run_name: dodge_report_curriculum
stages:
  - config: dodge_setup1.yaml
    stop: {metric: dodged, at_least: 0.98}
  - config: dodge_setup2.yaml
    stop: {metric: dodged, at_least: 0.95}
  - config: dodge_setup3.yaml
    stop: {metric: dodged, at_least: 0.90}
