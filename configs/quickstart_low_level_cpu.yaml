# A newcomer's first run on a laptop CPU: a few minutes, tiny batches.
# Trains the low-level (stand/hop) task at
# toy scale; it shows the pipeline end to end (config -> PPO -> checkpoints ->
# CSV/TensorBoard -> exported policy), not a useful controller.
task: low_level
run_name: quickstart_low_level_cpu
env:
  randomization: {enabled: false}
  core:
    scene:                # as configs/low_level_pendulum.yaml, but pyramidal cones (faster on a CPU):
      with_ball: false    # no ball in π_L's task, and the reduced model at
      preset: reduced     # 1/240 s: 8 physics steps a control period
      pelvis_floor: false # no floor-pelvis pair (it only acts after a fall)
ppo:
  num_timesteps: 20_000
  num_envs: 32
  episode_length: 200
  num_evals: 4
  num_eval_envs: 32
  unroll_length: 10
  batch_size: 32
  num_minibatches: 4
  num_updates_per_batch: 2
  policy_hidden: [128, 128]
  value_hidden: [128, 128]
