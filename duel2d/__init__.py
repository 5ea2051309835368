"""duel2d: a PettingZoo environment for two-agent 2D duels (docs/model.md §1), and for team duels (§5).

``duel2d.duel_v0`` is the env module (``parallel_env``, ``env``, ``raw_env``);
``DuelVectorEnv`` steps many arenas at once for training; both stand on :mod:`duel2d.world`,
the arenas' dynamics, geometry, rewards and observations, written once. ``EgoEnv`` is the
Gymnasium single-agent view, registered as ``duel2d/Ego-v0``. ``Outcome`` names the codes of
``infos[agent]["outcome"]``; :mod:`duel2d.layout` defines the observation layout
(``OBS_DIM``, ``ACT_DIM``, ``STATE_DIM`` and a slice per field, all exported here).
``duel2d.teams_v0`` (n against n, registered as ``duel2d/teams-v0``) and ``TeamVectorEnv`` stand on
:mod:`duel2d.teams_world`, the same world with n agents per seat; ``TeamLayout`` is their layout.
"""

import gymnasium
import pettingzoo

from duel2d import duel_v0, layout, teams_v0
from duel2d.ego import EgoEnv
from duel2d.layout import *  # noqa: F403  (OBS_DIM, ACT_DIM, STATE_DIM and the field slices)
from duel2d.outcome import Outcome
from duel2d.physics import DuelConfig
from duel2d.render import save_gif
from duel2d.teams_layout import TeamLayout
from duel2d.teams_vector import TeamVectorEnv
from duel2d.vector import DuelVectorEnv
from tomlconfig import ConfigError

__all__ = ["ConfigError", "DuelConfig", "DuelVectorEnv", "EgoEnv", "Outcome", "TeamLayout", "TeamVectorEnv",
           "duel_v0", "layout", "save_gif", "teams_v0", *layout.__all__]

if "duel2d/Ego-v0" not in gymnasium.registry:
    gymnasium.register(id="duel2d/Ego-v0", entry_point="duel2d.ego:EgoEnv")

# PettingZoo grew an env registry in 1.27; older releases have none.
if hasattr(pettingzoo, "register") and "duel2d/duel-v0" not in getattr(pettingzoo, "parallel_registry", {}):
    pettingzoo.register("parallel", "duel2d/duel-v0", entry_point="duel2d.duel_v0:parallel_env")
    pettingzoo.register("aec", "duel2d/duel-v0", entry_point="duel2d.duel_v0:env")
    pettingzoo.register("parallel", "duel2d/teams-v0", entry_point="duel2d.teams_v0:parallel_env")
    pettingzoo.register("aec", "duel2d/teams-v0", entry_point="duel2d.teams_v0:env")
