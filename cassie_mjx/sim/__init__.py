"""The simulation: the robot (``build_cassie``, generating ``assets/cassie.xml``), its world
(``scene``: floor, contact pairs, solver options), the ball (``ball``), the state layout and
sensors (``robot``), quaternions for JAX and NumPy (``rotations``), domain randomisation
(``randomize``) and offscreen rendering (``render``).
"""
