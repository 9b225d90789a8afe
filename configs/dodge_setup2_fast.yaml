# Ball setup 2 over the quicker-hop π_L (session 37): as
# configs/dodge_setup2_pendulum.yaml, but π_L's soles leave the floor 0.37 s
# after the command instead of 0.5 s, so that balls arriving within 0.6 s
# can pass under them (docs/high_level.md, session 37).
base: dodge_setup2_pendulum.yaml
run_name: dodge_setup2_fast
env:
  low_level_policy: shipped:low_level_pendulum_fast
