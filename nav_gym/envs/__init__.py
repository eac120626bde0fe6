"""The Gymnasium environment: :class:`nav_gym.envs.env.RedundantArmNavEnv`, its typed settings
(:mod:`nav_gym.envs.config`), its reward (:mod:`nav_gym.envs.reward`) and its reset options
(:mod:`nav_gym.envs.reset_options`). It is built from the simulation (:mod:`nav_gym.sim`), the
sensors (:mod:`nav_gym.sensing`), the actuation (:mod:`nav_gym.control`) and the kinematic model
(:mod:`nav_gym.kinematics`), and imports nothing above it.
"""
