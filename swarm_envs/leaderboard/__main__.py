"""``python -m swarm_envs.leaderboard``: the ``swarm-leaderboard`` console script."""

import sys

from swarm_envs.leaderboard.cli import main

sys.exit(main())
