# The from-scratch curriculum on one GPU: setup 1 from a random
# initialisation, then setup 2 warm-started from setup 1's last checkpoint,
# then setup 3 from setup 2's; no scripted controller, clone or teacher
# anywhere in training (dodge_setup{1,2,3}_scratch.yaml). Each stage ends at
# its step budget (ppo.num_timesteps) or once its deterministic evaluation
# after an epoch (1024 episodes on randomised models) reaches the stop rule.
#   python train.py configs/dodge_scratch_curriculum.yaml      (resume: --resume runs/<dir>)
run_name: dodge_scratch_curriculum
stages:
  - config: dodge_setup1_scratch.yaml
    stop: {metric: dodged, at_least: 0.995}
  - config: dodge_setup2_scratch.yaml
    stop: {metric: dodged, at_least: 0.975}
  - config: dodge_setup3_scratch.yaml
    stop: {metric: dodged, at_least: 0.99}
