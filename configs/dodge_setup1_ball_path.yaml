# Ball setup 1 with the ball-path observation (env.ball_path_obs: the
# ball's distance, closing speed and the pelvis's offset from its path;
# beyond the report), over the pendulum π_L. v_y stays fixed to 0, so
# Cassie hops over the ball; the scripted π_H does that with a hop toward
# the ball (tasks.dodge.evaluate.SETUP12_TOWARD; in place, the pendulum π_L's soles
# come down on the ball: docs/dodging.md, "The scripted π_H"). Stage 1 of
# configs/dodge_clone_curriculum.yaml, which trains the shipped
# dodge_setup1 from a DAgger clone on it; the base of the from-scratch
# configs (dodge_setup{1,2,3}_scratch.yaml). The clone alone:
#   python -m cassie_mjx.learning.distill configs/dodge_setup1_ball_path.yaml --out runs/clone1 \
#       --toward 0.5 --ramp 1.0 --envs 128 --iterations 8 --fit-steps 3000
base: dodge_setup1.yaml
run_name: dodge_setup1_ball_path
env:
  low_level_policy: low_level_pendulum
  ball_path_obs: true
