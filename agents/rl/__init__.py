"""A learned residual policy and its parts: the residual action wrapper
(a = clip(a_ref + scale * a_res, -1, 1), :mod:`agents.rl.residual`), the learner's observation
(:mod:`agents.rl.observation`), the residual SAC/TD3 updates (:mod:`agents.rl.algorithms`), the
HER buffer that relabels reference actions (:mod:`agents.rl.relabelling`), the hyperparameters
per algorithm (:mod:`agents.rl.hyperparameters`), the files a trained run consists of
(:mod:`agents.rl.run_files`) and the policy rebuilt from them (:mod:`agents.rl.loading`).
"""
