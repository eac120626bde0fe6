"""``python train.py``: ``nav-gym train`` from a checkout, the same command (:func:`agents.cli.train_main`).

Examples::

    python train.py                                  # SAC residual on the reference, sparse scenario
    python train.py --algo td3 --scenario cluttered --n-envs 2 --total-timesteps 300000
    python train.py --no-residual --algo ppo         # pure RL, same agent on the unwrapped env
    python train.py --env sensor_noise_std=0.01 --her --learning-starts 1000
    python train.py --resume runs/sac_residual_sparse_kuka_iiwa_seed0 --total-timesteps 400000

``python train.py --help`` lists the options.
"""

import sys

from agents.cli import train_main as main

__all__ = ["main"]

if __name__ == "__main__":
    sys.exit(main())
