# π_H for a rolling cylinder (beyond the report), learned from a random
# initialisation with Brax PPO, no teacher: setup 3's directions (all
# around) and speeds, and an object drawn per episode, a solid cylinder
# lying on its side that rolls perpendicular to its axis, its length in
# [0.5, 2.0] m and its diameter in [0.12, 0.25] m. A long one cannot be
# side-stepped and must be hopped; a short one can be either. π_H observes
# the object's length, radius and axis (env.object_obs; a ball gives length 0
# in the same layout). Domain randomisation as in setup 3's config.
#   python train.py configs/dodge_cylinder_scratch.yaml
base: dodge_setup3_scratch.yaml
run_name: dodge_cylinder_scratch
env:
  low_level:
    # The kinematic object of the setup configs (a mocap body at constant
    # speed, turned as it rolls), its touches of Cassie found by MJX's
    # cylinder-capsule and cylinder-sphere contacts.
    core: {scene: {ball: {shape: cylinder, radius: 0.09, length: 1.25, mass: 3.0, touch: contacts}}}
  ball_setup: {length: [0.5, 2.0], diameter: [0.12, 0.25]}
  object_obs: true
