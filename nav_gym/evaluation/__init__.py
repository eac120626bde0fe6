"""Policy-agnostic evaluation on a fixed suite of seeded episodes (:func:`evaluate`).

The policy protocol and the one registry of policy names (:mod:`nav_gym.evaluation.policies`),
one episode and its metrics (:mod:`nav_gym.evaluation.episode`), the checked inputs and the
runner (:mod:`nav_gym.evaluation.runner`), the named suites (:mod:`nav_gym.evaluation.suites`),
the output folder (:mod:`nav_gym.evaluation.output`), progress (:mod:`nav_gym.evaluation.progress`)
and the suite run itself (:mod:`nav_gym.evaluation.evaluator`), whose public names are these.
"""

from nav_gym.evaluation.evaluator import (DEFAULT_EPISODES, DEFAULT_SEED, DEFAULT_SUITE, RECORD_KEYS, Interrupted,
                                          Policy, PolicySpec, SetupError, builtin_policy_names, default_out_dir,
                                          default_workers, evaluate, make_env, open_runner, resolve_policy,
                                          resolve_scenarios, run_episode)

__all__ = ["DEFAULT_SEED", "DEFAULT_EPISODES", "DEFAULT_SUITE", "SetupError", "Interrupted", "Policy", "PolicySpec",
           "builtin_policy_names", "resolve_policy", "resolve_scenarios", "default_workers", "make_env",
           "open_runner", "run_episode", "evaluate", "default_out_dir", "RECORD_KEYS"]
