"""Shared helpers for the duel2d environment tests.

Every constant the tests use by hand comes from docs/model.md §1:
arena [-10, 10]^2, O1 = [-5, -1] x [-2, 4], O2 = [1, 5] x [-4, 2], radius 0.2 m,
dt 0.1 s, a_max 2, v_max 2, eta 0.8, d_max 3, phi_max 30 deg, heading_eps 1e-3,
d_safe 3.5, sigma 1, k_ang 0.02, k_dist 0.03, terminal +-10.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import duel2d  # noqa: F401  (registers duel2d/duel-v0 and duel2d/Ego-v0)
from duel2d import duel_v0

# docs/model.md §1 constants, written out by hand (not read from the code under test).
HALF = 10.0
RADIUS = 0.2
DT = 0.1
A_MAX = 2.0
V_MAX = 2.0
ETA = 0.8
D_MAX = 3.0
PHI_MAX = math.radians(30.0)
HEADING_EPS = 1e-3
D_SAFE, SIGMA, K_ANG, K_DIST, WIN = 3.5, 1.0, 0.02, 0.03, 10.0
O1 = (-5.0, -1.0, -2.0, 4.0)
O2 = (1.0, 5.0, -4.0, 2.0)
OBSTACLES = (O1, O2)

# Corners of the arena far from everything: agents parked there never see each other.
FAR = {"nw": (-9.0, 9.0), "ne": (9.0, 9.0), "sw": (-9.0, -9.0), "se": (9.0, -9.0)}


def box_distance(p, box) -> float:
    """Distance from the point p to the axis-aligned box (xmin, xmax, ymin, ymax); 0 inside."""
    x, y = p
    xmin, xmax, ymin, ymax = box
    dx = max(xmin - x, 0.0, x - xmax)
    dy = max(ymin - y, 0.0, y - ymax)
    return math.hypot(dx, dy)


def place(positions, velocities=None, headings=None, seed=0, render_mode=None, **overrides):
    """A parallel env reset with agents placed (world frame); returns (env, observations, infos)."""
    env = duel_v0.parallel_env(render_mode=render_mode, **overrides)
    options = {"positions": positions}
    if velocities:
        options["velocities"] = velocities
    if headings:
        options["headings"] = headings
    observations, infos = env.reset(seed=seed, options=options)
    return env, observations, infos


def act(env, a=(0.0, 0.0), b=(0.0, 0.0)):
    """One step with own-frame actions for both seats (float32 arrays, as a policy gives them)."""
    return env.step({"a": np.asarray(a, dtype=np.float32), "b": np.asarray(b, dtype=np.float32)})


def unit(x, y):
    n = math.hypot(x, y)
    return (x / n, y / n)


def expected_shaping(cos_self, cos_opp, d):
    """docs/model.md §1.5 by hand: k_ang r_ang + k_dist w(d) r_ang."""
    r_ang = (cos_self - cos_opp) / 2.0
    w = math.exp(-((d - D_SAFE) ** 2) / (2.0 * SIGMA ** 2))
    return K_ANG * r_ang + K_DIST * w * r_ang


@pytest.fixture
def one_torch_thread():
    """Tiny networks on 2 shared cores run faster on one thread; the count is restored after."""
    from league.play import torch_threads

    with torch_threads(1):
        yield


@pytest.fixture
def ray_local():
    """A local Ray on one CPU for an RLlib test; skips where the ``rllib`` extra is not installed."""
    reason = "RLlib is in the rllib extra, not in test: pip install -e '.[test,rllib]'"
    ray = pytest.importorskip("ray", reason=reason)
    pytest.importorskip("ray.rllib", reason=reason)
    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()
