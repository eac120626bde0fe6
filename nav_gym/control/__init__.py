"""How an action reaches the joints: Sat (25), the trajectory generator (24), RISE (28) and PD
(:mod:`nav_gym.control.actuation`), the velocity and torque control modes built from them
(:mod:`nav_gym.control.modes`), and the stability bound of the discrete inner loop
(:mod:`nav_gym.control.stability`).
"""
