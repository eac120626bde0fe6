"""What the arm's sensors read: the sensor seam and its registry (:mod:`nav_gym.sensing.sensor`),
the paper's range rays (:mod:`nav_gym.sensing.rays`) and the obstacle-only world they are cast
in (:mod:`nav_gym.sensing.world`). Where the detection points sit on the arm is kinematics
(:mod:`nav_gym.kinematics.layouts`).
"""
