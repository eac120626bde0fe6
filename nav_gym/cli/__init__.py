"""The command line of the environment: the ``--env KEY=VALUE`` vocabulary and :class:`CommandError`
(:mod:`nav_gym.cli.settings`), the ``evaluate`` and ``bench`` commands (:mod:`nav_gym.cli.evaluate`,
:mod:`nav_gym.cli.bench`) and the runner every ``nav-gym`` subcommand goes through
(:mod:`nav_gym.cli.dispatch`). ``nav-gym`` itself (:mod:`agents.cli`) adds ``train`` and ``compare``.
``python -m nav_gym.cli evaluate|bench`` runs this package's commands alone.
"""

from nav_gym.cli.bench import Bench
from nav_gym.cli.dispatch import PROG, commands, main, run_commands
from nav_gym.cli.evaluate import Evaluate
from nav_gym.cli.settings import CommandError, EnvSettings, env_settings, parse_env_setting

__all__ = ["EnvSettings", "parse_env_setting", "env_settings", "CommandError", "Evaluate", "Bench", "PROG", "commands",
           "run_commands", "main"]
