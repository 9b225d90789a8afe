# π_L on the pendulum reference (sessions 27-28): the hop's horizontal motion is
# a linear inverted pendulum over planted feet, with the centre of pressure
# inside the sole up to 1 m/s (docs/low_level.md, "Dynamics of the
# horizontal motion"); everything else as configs/low_level.yaml.
#   python train.py configs/low_level_pendulum.yaml
#   (from the shipped π_L's run: --init-from runs/<low_level run>)
base: low_level.yaml
run_name: low_level_pendulum
env:
  jump:
    launch: pendulum
    foot_placement: 1.0     # the legs lean so that the stance feet stay planted
    recover_time: 0.45      # brakes with the centre of pressure inside the sole at 1 m/s
    toe_feedforward: 1.0    # the toe torque that holds the centre of pressure there (up to
                            # 28 N m a foot at 1 m/s; the residual alone reaches 6 N m)
    load_shift: 1.0         # the legs' thrust that moves the load to the trailing foot
                            # sideways (session 28; up to 97 N m a knee at 1 m/s)
    landing_feedforward: 0.0  # both at launch only: the shipped π_L lands 85 % of 48
                            # moving hops so, 73 % with them at landing too (session 28)
  reward:
    pelvis_vel: 0.6         # as session 15's leaning run (ramp reference, planted feet)
