# The shipped π_H of all three setups (dodge_setup1, dodge_setup2,
# dodge_setup3 in cassie_mjx/assets/policies/manifest.yaml), one stage each:
# Brax PPO fine-tuning a DAgger clone of the scripted π_H
# (cassie_mjx.learning.distill), over the pendulum π_L (setup 2: its quicker hop,
# low_level_pendulum_fast), with the ball-path observation. Each stage makes
# its clone first (DIR/<stage>_clone/; `clone:` holds
# cassie_mjx.learning.distill.Options, the teacher of each shipped π_H), then trains
# PPO from it with the clone's observation normaliser held, no domain
# randomisation and no entropy bonus (docs/training.md, "Starting from a
# clone (`distill`)"), and ends at its
# step budget or at the dodge target: reached by its training episodes,
# then confirmed by a deterministic evaluation of that checkpoint
# (stop.confirm). DIR/timing.json adds up the wall time. One NVIDIA H200
# at 8192 envs runs all three stages, clones included, in 18.5 min.
#   python train.py configs/dodge_clone_curriculum.yaml      (resume: --resume runs/<dir>)
run_name: dodge_clone_curriculum
stages:
  - config: dodge_setup1_ball_path.yaml
    clone: {envs: 128, iterations: 8, fit_steps: 3000, ramp: 1.0, toward: 0.5}
    set: &finetune [ppo.update_normalizer=false, env.low_level.randomization.enabled=false, ppo.entropy_cost=0,
                    ppo.learning_rate=1e-4, ppo.fresh_resets=true, ppo.num_timesteps=16_000_000, ppo.num_evals=15]
    stop: {metric: dodged, at_least: 0.98}
  - config: dodge_setup2_ball_path_fast.yaml
    clone: {envs: 128, iterations: 8, fit_steps: 3000, ramp: 1.0, toward: 0.5}
    set: *finetune
    stop: {metric: dodged, at_least: 0.95}
  - config: dodge_setup3_ball_path.yaml
    clone: {envs: 128, iterations: 8, fit_steps: 3000, ramp: 1.0, side: preferred}
    set: *finetune
    # 3 points above the issue's 90 %: the stop's evaluation (1024 episodes)
    # and the held-out 1000 balls are different draws, and this stage's
    # policies reach 97-98 %, so the margin costs little.
    stop: {metric: dodged, at_least: 0.93}
