# π_L on a quicker pendulum hop: the soles leave the floor 0.37 s after the
# command instead of 0.5 s, so that a setup-2 ball that arrives within
# 0.6 s can still pass under them. Shallower, shorter crouch (0.86 m in
# 0.2 s) and a shorter push-off (5 control steps); flight, landing and the
# feed-forwards as configs/low_level_pendulum.yaml (docs/low_level.md). It
# trains the shipped low_level_pendulum_fast from low_level_pendulum's
# parameters:
#   python train.py configs/low_level_pendulum_fast.yaml --init-from low_level_pendulum
base: low_level_pendulum.yaml
run_name: low_level_pendulum_fast
env:
  jump:
    crouch_height: 0.86
    crouch_time: 0.2
    push_time: 0.167
