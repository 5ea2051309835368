"""The layout of duel_v0's observations, actions and state (docs/model.md §1.6), defined once.

Every module that builds or reads an observation uses these names instead of literal
indices. An own-frame observation (``OBS_DIM`` = 28 float32 entries) is::

    [ 0: 2] OWN_POSITION   own position / 10
    [ 2: 4] OWN_VELOCITY   own velocity / v_max
    [ 4: 6] OWN_HEADING    own unit heading
    [ 6: 8] OPP_POSITION   the opponent's position / 10
    [ 8:10] OPP_VELOCITY   the opponent's velocity / v_max
    [10:12] OPP_HEADING    the opponent's unit heading
    [12:20] ENCODING_OBSTACLES  both obstacles (xmin, xmax, ymin, ymax) / 10, sorted by (xmin, ymin)
    [20:28] ENCODING_CORNERS    the arena's 4 corners (x, y) / 10, counter-clockwise from the lowest

``OWN`` = [0:6], ``OPP`` = [6:12], ``KINEMATICS`` = [0:12] (what changes every step) and
``ENCODING`` = [12:28] (the fixed environment encoding e). An action is ``ACT_DIM`` = 2
numbers, an acceleration (ax, ay) in the agent's own frame.

The world-frame ``state()`` (``STATE_DIM`` = 28) groups by quantity instead, seat a then b:
``STATE_POSITIONS`` [0:4], ``STATE_VELOCITIES`` [4:8], ``STATE_HEADINGS`` [8:12], then
``STATE_ENCODING`` [12:28] (e in the world frame, which is seat a's frame).
"""

from __future__ import annotations

NUM_OBSTACLES = 2  # the encoding has room for exactly this many boxes
ACT_DIM = 2

OWN_POSITION, OWN_VELOCITY, OWN_HEADING = slice(0, 2), slice(2, 4), slice(4, 6)
OPP_POSITION, OPP_VELOCITY, OPP_HEADING = slice(6, 8), slice(8, 10), slice(10, 12)
OWN, OPP = slice(0, 6), slice(6, 12)
KINEMATICS = slice(0, 12)
ENCODING_OBSTACLES = slice(12, 12 + 4 * NUM_OBSTACLES)
ENCODING_CORNERS = slice(ENCODING_OBSTACLES.stop, ENCODING_OBSTACLES.stop + 8)
ENCODING = slice(KINEMATICS.stop, ENCODING_CORNERS.stop)
OBS_DIM = ENCODING.stop  # 28

STATE_POSITIONS, STATE_VELOCITIES, STATE_HEADINGS = slice(0, 4), slice(4, 8), slice(8, 12)
STATE_ENCODING = slice(12, OBS_DIM)
STATE_DIM = STATE_ENCODING.stop  # 28

__all__ = ["ACT_DIM", "ENCODING", "ENCODING_CORNERS", "ENCODING_OBSTACLES", "KINEMATICS", "NUM_OBSTACLES",
           "OBS_DIM", "OPP", "OPP_HEADING", "OPP_POSITION", "OPP_VELOCITY", "OWN", "OWN_HEADING", "OWN_POSITION",
           "OWN_VELOCITY", "STATE_DIM", "STATE_ENCODING", "STATE_HEADINGS", "STATE_POSITIONS", "STATE_VELOCITIES"]
