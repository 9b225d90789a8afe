# A newcomer's first run on a laptop CPU (the default of `python train.py`):
# the hierarchical system end to end at toy scale. π_H learns with PPO (Brax's parts, cassie_mjx/learning/ppo.py)
# on ball setup 1 while the shipped, frozen π_L runs inside every env step.
# Minutes on 2 cores (most of it JIT compilation); the progress bar and
# progress.csv show the 0/1 reward of the report rising. Not a dodging
# controller: that takes the GPU configs (configs/dodge_clone_curriculum.yaml).
task: dodge
run_name: quickstart_cpu
env:
  ball_setup: {distance: [3.5, 6.0], speed: [1.75, 1.75], angle: [0.0, 0.0]}
  fix_vy: true
  # The shipped π_L (cassie_mjx/assets/policies/manifest.yaml). It
  # simulates 8 physics steps of 1/240 s a control step (the reduced
  # model), which keeps this run to about 2 minutes on 2 cores.
  low_level_policy: low_level_pendulum
  low_level:
    randomization: {enabled: false}
    # The ball's touches of Cassie in closed form, not through 9 contact
    # pairs (ball.BallConfig.touch; docs/model.md): the same learning
    # curve, 9 % more env steps/s here.
    # No floor-pelvis pair: it only holds up a fallen robot, after the
    # episode's end (scene.SceneConfig.pelvis_floor).
    core: {scene: {ball: {touch: geometry}, pelvis_floor: false}}
ppo:
  obs_clip: 5.0          # normalised observations clipped to [-5, 5] (docs/training.md, "PPO")
  num_timesteps: 30_720
  num_envs: 32
  episode_length: 150
  num_evals: 7
  run_evals: false
  unroll_length: 10
  batch_size: 32
  num_minibatches: 4
  num_updates_per_batch: 4
  learning_rate: 1.0e-3
  entropy_cost: 1.0e-2
  policy_hidden: [64, 64]
  value_hidden: [64, 64]
