"""Physics, geometry, outcomes and rewards of duel_v0 against hand-computed cases (docs/model.md §1.1-§1.5).

States are placed with ``reset(options=...)`` in the world frame and read back from the world's
lists ``env.world.positions``, ``.velocities``, ``.headings`` (index 0 = seat a, 1 = seat b) or from infos.
Expected values are computed here from the formulas of docs/model.md, never copied from a run.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import (
    D_MAX,
    DT,
    ETA,
    FAR,
    HALF,
    HEADING_EPS,
    OBSTACLES,
    RADIUS,
    V_MAX,
    WIN,
    act,
    box_distance,
    expected_shaping,
    place,
    unit,
)

from duel2d import DuelConfig, Outcome, duel_v0

TOL = 1e-9


def reflect(v, n):
    """docs/model.md §1.2 by hand: eta (v - 2 (v . n) n)."""
    v, n = np.asarray(v, float), np.asarray(n, float)
    return ETA * (v - 2.0 * (v @ n) * n)


# --- motion (docs/model.md §1.1) ----------------------------------------------------------------

def test_free_flight_is_semi_implicit_euler_over_several_steps():
    pa, pb = (-8.0, -8.0), (8.0, 8.0)
    env, *_ = place({"a": pa, "b": pb})
    ua = (1.0, 0.5)          # inside the box: a = u
    ub_own = (0.5, -1.0)     # seat b's own frame; in the world it is (-0.5, 1.0)
    ub_world = (-0.5, 1.0)
    p = [np.array(pa), np.array(pb)]
    v = [np.zeros(2), np.zeros(2)]
    for _ in range(5):
        act(env, ua, ub_own)
        for i, a in enumerate((ua, ub_world)):
            v[i] = v[i] + np.array(a) * DT      # v' = v + a dt
            p[i] = p[i] + v[i] * DT             # p' = p + v' dt
        for i in range(2):
            np.testing.assert_allclose(env.world.velocities[i], v[i], atol=TOL)
            np.testing.assert_allclose(env.world.positions[i], p[i], atol=TOL)
    # Closed form after k = 5 steps from rest: v = k a dt, p = p0 + a dt^2 k (k + 1) / 2.
    np.testing.assert_allclose(env.world.velocities[0], (0.5, 0.25), atol=TOL)
    np.testing.assert_allclose(env.world.positions[0], (-8.0 + 0.15, -8.0 + 0.075), atol=TOL)
    np.testing.assert_allclose(env.world.positions[1], (8.0 - 0.075, 8.0 + 0.15), atol=TOL)


def test_acceleration_is_clipped_per_component():
    env, *_ = place({"a": (-8.0, -8.0), "b": (8.0, 8.0)})
    act(env, (5.0, -0.5), (-7.0, 3.0))
    # a: clip((5, -0.5)) = (2, -0.5) -> v = (0.2, -0.05), p = p0 + (0.02, -0.005).
    np.testing.assert_allclose(env.world.velocities[0], (0.2, -0.05), atol=TOL)
    np.testing.assert_allclose(env.world.positions[0], (-8.0 + 0.02, -8.0 - 0.005), atol=TOL)
    # b: clip((-7, 3)) = (-2, 2) in its frame, (2, -2) in the world -> v = (0.2, -0.2).
    np.testing.assert_allclose(env.world.velocities[1], (0.2, -0.2), atol=TOL)
    np.testing.assert_allclose(env.world.positions[1], (8.02, 7.98), atol=TOL)


def test_speed_is_clamped_at_v_max():
    env, *_ = place({"a": (-8.0, -8.0), "b": (8.0, 8.0)}, velocities={"a": (1.9, 0.0)})
    act(env, (2.0, 2.0))
    # v' = (1.9 + 0.2, 0 + 0.2) = (2.1, 0.2), |v'| = sqrt(4.45) > 2 -> v = 2 (2.1, 0.2) / sqrt(4.45).
    expected_v = 2.0 * np.array([2.1, 0.2]) / math.sqrt(4.45)
    np.testing.assert_allclose(env.world.velocities[0], expected_v, atol=TOL)
    np.testing.assert_allclose(env.world.positions[0], np.array([-8.0, -8.0]) + expected_v * DT, atol=TOL)
    assert math.hypot(*env.world.velocities[0]) == pytest.approx(V_MAX, abs=1e-12)


def test_speed_never_exceeds_v_max_under_full_thrust():
    env, *_ = place({"a": (-8.0, -8.0), "b": (8.0, 8.0)})
    for _ in range(20):
        act(env, (2.0, 2.0), (0.0, 0.0))
        assert math.hypot(*env.world.velocities[0]) <= V_MAX + 1e-12
    # 20 steps of (0.2, 0.2) would give |v| = 4 sqrt 2 without the clamp.
    assert math.hypot(*env.world.velocities[0]) == pytest.approx(V_MAX, abs=1e-12)


def test_seat_b_action_is_applied_rotated_by_180_degrees():
    env, *_ = place({"a": (-8.0, -8.0), "b": (8.0, 8.0)})
    observations, *_ = act(env, (0.0, 0.0), (1.0, 0.5))
    # Own-frame (1, 0.5) is world (-1, -0.5): v = (-0.1, -0.05), p = (8 - 0.01, 8 - 0.005).
    np.testing.assert_allclose(env.world.velocities[1], (-0.1, -0.05), atol=TOL)
    np.testing.assert_allclose(env.world.positions[1], (7.99, 7.995), atol=TOL)
    # In its own frame b sees itself at -p and moving along its action: v / v_max = (0.05, 0.025).
    np.testing.assert_allclose(observations["b"][:4], (-0.799, -0.7995, 0.05, 0.025), atol=1e-6)
    # Seat a sees b in world coordinates.
    np.testing.assert_allclose(observations["a"][6:10], (0.799, 0.7995, -0.05, -0.025), atol=1e-6)


def test_reset_without_options_spawns_in_the_spawn_boxes_at_rest_facing_the_centre():
    env = duel_v0.parallel_env()
    for seed in range(10):
        env.reset(seed=seed)
        (ax, ay), (bx, by) = env.world.positions
        assert -9.0 <= ax <= -6.0 and -9.0 <= ay <= -6.0
        assert 6.0 <= bx <= 9.0 and 6.0 <= by <= 9.0
        assert env.world.velocities == [[0.0, 0.0], [0.0, 0.0]]
        np.testing.assert_allclose(env.world.headings[0], unit(-ax, -ay), atol=TOL)
        np.testing.assert_allclose(env.world.headings[1], unit(-bx, -by), atol=TOL)


# --- contacts (docs/model.md §1.2) --------------------------------------------------------------

# (name, start p0, start v0, inward normal n, the wall's coordinate along n's axis)
WALL_CASES = [
    ("right-normal", (9.75, 0.0), (2.0, 0.0), (-1.0, 0.0)),
    ("left-normal", (-9.75, 0.0), (-2.0, 0.0), (1.0, 0.0)),
    ("top-normal", (0.0, 9.75), (0.0, 2.0), (0.0, -1.0)),
    ("bottom-normal", (0.0, -9.75), (0.0, -2.0), (0.0, 1.0)),
    ("right-oblique", (9.75, 0.0), (1.2, 1.6), (-1.0, 0.0)),
    ("left-oblique", (-9.75, 6.0), (-1.6, -1.2), (1.0, 0.0)),
    ("top-oblique", (-6.0, 9.75), (-0.6, 1.8), (0.0, -1.0)),
    ("bottom-oblique", (7.0, -9.75), (1.0, -1.5), (0.0, 1.0)),
]


def far_from(p):
    """A parking corner for the other agent, the one farthest from p (well out of range)."""
    return max(FAR.values(), key=lambda q: math.dist(p, q))


@pytest.mark.parametrize("name,p0,v0,n", WALL_CASES, ids=[c[0] for c in WALL_CASES])
def test_wall_reflection_ends_touching_with_damped_mirror_velocity(name, p0, v0, n):
    env, *_ = place({"a": p0, "b": far_from(p0)}, velocities={"a": v0})
    act(env)
    p0, v0, n = np.array(p0), np.array(v0), np.array(n)
    free = p0 + v0 * DT                      # where it would be without the wall
    axis = int(np.argmax(np.abs(n)))         # the coordinate the wall constrains
    wall = -n[axis] * HALF                   # x = +-10 or y = +-10
    assert abs(free[axis] - wall) < RADIUS   # the step really penetrates the wall
    expected_p = free.copy()
    expected_p[axis] = wall + n[axis] * RADIUS   # centre at wall -/+ radius
    expected_v = reflect(v0, n)
    np.testing.assert_allclose(env.world.positions[0], expected_p, atol=1e-9)
    np.testing.assert_allclose(env.world.velocities[0], expected_v, atol=1e-9)
    np.testing.assert_allclose(env.world.headings[0], expected_v / np.linalg.norm(expected_v), atol=1e-9)


@pytest.mark.parametrize("name,p0,v0,n", WALL_CASES[:4], ids=[c[0] for c in WALL_CASES[:4]])
def test_after_a_wall_bounce_the_agent_flies_off_freely(name, p0, v0, n):
    env, *_ = place({"a": p0, "b": far_from(p0)}, velocities={"a": v0})
    act(env)
    p1, v1 = np.array(env.world.positions[0]), np.array(env.world.velocities[0])
    act(env)
    # No second correction: a plain free-flight step away from the wall.
    np.testing.assert_allclose(env.world.velocities[0], v1, atol=1e-12)
    np.testing.assert_allclose(env.world.positions[0], p1 + v1 * DT, atol=1e-9)


# (name, start p0, start v0, outward face normal n, face coordinate along n's axis)
FACE_CASES = [
    ("O2-left-normal", (0.75, 0.0), (2.0, 0.0), (-1.0, 0.0), 1.0),
    ("O2-top-oblique", (3.0, 2.25), (1.2, -1.6), (0.0, 1.0), 2.0),
    ("O1-right-oblique", (-0.75, 1.0), (-1.6, 1.2), (1.0, 0.0), -1.0),
    ("O1-bottom-normal", (-3.0, -2.25), (0.0, 2.0), (0.0, -1.0), -2.0),
    ("O2-bottom-oblique", (2.0, -4.25), (-0.8, 1.6), (0.0, -1.0), -4.0),
    ("O1-left-normal", (-5.25, 0.0), (2.0, 0.0), (-1.0, 0.0), -5.0),
]


@pytest.mark.parametrize("name,p0,v0,n,face", FACE_CASES, ids=[c[0] for c in FACE_CASES])
def test_obstacle_face_reflection(name, p0, v0, n, face):
    env, *_ = place({"a": p0, "b": far_from(p0)}, velocities={"a": v0})
    act(env)
    p0, v0, n = np.array(p0), np.array(v0), np.array(n)
    free = p0 + v0 * DT
    axis = int(np.argmax(np.abs(n)))
    assert abs(free[axis] - face) < RADIUS
    expected_p = free.copy()
    expected_p[axis] = face + n[axis] * RADIUS
    np.testing.assert_allclose(env.world.positions[0], expected_p, atol=1e-9)
    np.testing.assert_allclose(env.world.velocities[0], reflect(v0, n), atol=1e-9)


@pytest.mark.parametrize("p0,v0,corner", [
    ((5.3, 2.05), (-2.0, 0.0), (5.0, 2.0)),    # O2's top-right vertex, hit off-diagonal
    ((5.3, 2.1), (-2.0, 0.0), (5.0, 2.0)),     # the same vertex, hit at 45 degrees
    ((-5.1, -2.3), (0.0, 2.0), (-5.0, -2.0)),  # O1's bottom-left vertex
    ((0.85, -4.25), (1.0, 1.0), (1.0, -4.0)),   # O2's bottom-left vertex, from below-left
])
def test_obstacle_corner_reflection_uses_the_normal_from_the_vertex(p0, v0, corner):
    env, *_ = place({"a": p0, "b": far_from(p0)}, velocities={"a": v0})
    act(env)
    free = np.array(p0) + np.array(v0) * DT
    offset = free - np.array(corner)
    # The free end point lies in the vertex's region and inside the contact radius.
    assert np.linalg.norm(offset) < RADIUS
    n = offset / np.linalg.norm(offset)
    np.testing.assert_allclose(env.world.positions[0], np.array(corner) + RADIUS * n, atol=1e-9)
    np.testing.assert_allclose(env.world.velocities[0], reflect(v0, n), atol=1e-9)


def test_worked_corner_example_by_hand():
    # p0 = (5.3, 2.1), v = (-2, 0): p' = (5.1, 2.1), n = (1, 1)/sqrt 2 from vertex (5, 2).
    # v - 2 (v.n) n = (-2, 0) - 2 (-sqrt 2) (1, 1)/sqrt 2 = (0, 2); times eta: (0, 1.6).
    env, *_ = place({"a": (5.3, 2.1), "b": FAR["nw"]}, velocities={"a": (-2.0, 0.0)})
    act(env)
    s = RADIUS / math.sqrt(2.0)
    np.testing.assert_allclose(env.world.positions[0], (5.0 + s, 2.0 + s), atol=1e-9)
    np.testing.assert_allclose(env.world.velocities[0], (0.0, 1.6), atol=1e-9)


@pytest.mark.parametrize("p0,v0,normals", [
    ((9.75, 9.75), (math.sqrt(2.0), math.sqrt(2.0)), [(-1.0, 0.0), (0.0, -1.0)]),
    ((-9.75, -9.78), (-1.2, -1.6), [(1.0, 0.0), (0.0, 1.0)]),
    ((9.78, -9.75), (1.6, -1.2), [(-1.0, 0.0), (0.0, 1.0)]),
])
def test_arena_corner_applies_both_reflections(p0, v0, normals):
    env, *_ = place({"a": p0, "b": far_from(p0)}, velocities={"a": v0})
    act(env)
    # Two walls, both reflections: each negates one component and scales by eta -> -eta^2 v.
    v = np.array(v0)
    for n in normals:
        v = reflect(v, n)
    np.testing.assert_allclose(v, -ETA ** 2 * np.array(v0), atol=1e-12)
    np.testing.assert_allclose(env.world.velocities[0], v, atol=1e-9)
    corner = np.sign(p0) * (HALF - RADIUS)
    np.testing.assert_allclose(env.world.positions[0], corner, atol=1e-9)


def _inside_and_clear(p, tol=1e-6):
    x, y = p
    inside = abs(x) <= HALF - RADIUS + tol and abs(y) <= HALF - RADIUS + tol
    return inside and all(box_distance(p, box) >= RADIUS - tol for box in OBSTACLES)


@pytest.mark.parametrize("start,thrust,target", [
    ((8.0, 0.0), (2.0, 0.0), "right wall"),
    ((-8.0, 6.0), (-2.0, 0.0), "left wall"),
    ((0.0, 8.0), (0.0, 2.0), "top wall"),
    ((6.0, -8.0), (0.0, -2.0), "bottom wall"),
    ((8.0, 8.0), (2.0, 2.0), "arena corner"),
    ((0.0, 0.0), (2.0, 0.0), "O2 left face"),
    ((0.0, 0.0), (-2.0, 0.0), "O1 right face"),
    ((3.0, 5.0), (0.0, -2.0), "O2 top face"),
    ((-3.0, -5.0), (0.0, 2.0), "O1 bottom face"),
    ((7.0, 4.0), (-2.0, -2.0), "O2 top-right vertex"),
    ((-7.0, -4.0), (2.0, 2.0), "O1 bottom-left vertex"),
])
def test_no_tunnelling_at_v_max(start, thrust, target):
    v0 = 0.99 * V_MAX * np.array(thrust) / np.linalg.norm(thrust)   # already near top speed
    env, *_ = place({"a": start, "b": far_from(start)}, velocities={"a": v0})
    closest = math.inf
    for _ in range(150):
        act(env, thrust)
        position = env.world.positions[0]
        assert _inside_and_clear(position), f"agent left the free space at {position} ({target})"
        walls = HALF - max(abs(env.world.positions[0][0]), abs(env.world.positions[0][1]))
        closest = min(closest, walls, *(box_distance(env.world.positions[0], b) for b in OBSTACLES))
    assert closest == pytest.approx(RADIUS, abs=0.05), f"the agent never reached the {target}"


# --- heading and attack angles (docs/model.md §1.3) ---------------------------------------------

def test_initial_heading_points_to_the_centre():
    env, *_ = place({"a": (-8.0, -6.0), "b": (6.0, 8.0)})
    # (8, 6)/10 and (-6, -8)/10.
    np.testing.assert_allclose(env.world.headings[0], (0.8, 0.6), atol=TOL)
    np.testing.assert_allclose(env.world.headings[1], (-0.6, -0.8), atol=TOL)


@pytest.mark.parametrize("speed", [0.0, 0.0005, HEADING_EPS])
def test_heading_is_kept_at_or_below_heading_eps(speed):
    env, *_ = place({"a": (-8.0, -8.0), "b": (8.0, 8.0)}, velocities={"a": (speed, 0.0)},
                    headings={"a": (0.0, 1.0)})
    act(env)
    assert math.hypot(*env.world.velocities[0]) <= HEADING_EPS
    np.testing.assert_allclose(env.world.headings[0], (0.0, 1.0), atol=TOL)


def test_heading_is_kept_when_a_bounce_leaves_the_agent_slower_than_heading_eps():
    # a creeps into the right wall at 1.2e-3 m/s (> heading_eps) from 5e-5 m short of touching:
    # p' = 9.79995 + 1.2e-4 = 9.80007 (7e-5 m into the wall) -> pushed back to 9.8, and
    # v = eta (-1.2e-3, 0) = (-9.6e-4, 0). After the step |v| = 9.6e-4 <= 1e-3, so h keeps
    # its last value (0, 1) (docs/model.md §1.3); it must not take the pre-contact direction (1, 0).
    env, *_ = place({"a": (9.8 - 5e-5, 0.0), "b": FAR["sw"]}, velocities={"a": (1.2e-3, 0.0)},
                    headings={"a": (0.0, 1.0)})
    act(env)
    np.testing.assert_allclose(env.world.positions[0], (10.0 - RADIUS, 0.0), atol=1e-9)
    np.testing.assert_allclose(env.world.velocities[0], (-ETA * 1.2e-3, 0.0), atol=1e-12)
    np.testing.assert_allclose(env.world.headings[0], (0.0, 1.0), atol=TOL)


@pytest.mark.parametrize("v0", [(0.0011, 0.0), (0.3, -0.4), (-1.2, 1.6)])
def test_heading_follows_velocity_above_heading_eps(v0):
    env, *_ = place({"a": (-8.0, -8.0), "b": (8.0, 8.0)}, velocities={"a": v0},
                    headings={"a": (0.0, 1.0)})
    act(env)
    np.testing.assert_allclose(env.world.headings[0], unit(*v0), atol=TOL)


def test_heading_option_is_normalised():
    env, obs, _ = place({"a": (-8.0, -8.0), "b": (8.0, 8.0)}, headings={"a": (3.0, 4.0)})
    np.testing.assert_allclose(env.world.headings[0], (0.6, 0.8), atol=TOL)
    np.testing.assert_allclose(obs["a"][4:6], (0.6, 0.8), atol=1e-7)


def test_attack_angles_by_hand():
    # b is straight above a at distance 5 (out of range, so the game goes on).
    ha = unit(1.0, 1.0)        # 45 degrees off the line a -> b = (0, 1)
    hb = (0.6, -0.8)           # line b -> a = (0, -1): cos theta_b = 0.8
    env, _, reset_infos = place({"a": (-8.0, -8.0), "b": (-8.0, -3.0)}, headings={"a": ha, "b": hb})
    _, _, term, trunc, infos = act(env)
    theta_a, theta_b = math.pi / 4, math.acos(0.8)
    for info in (reset_infos, infos):
        assert info["a"]["theta_self"] == pytest.approx(theta_a, abs=1e-9)
        assert info["a"]["theta_opp"] == pytest.approx(theta_b, abs=1e-9)
        assert info["b"]["theta_self"] == pytest.approx(theta_b, abs=1e-9)
        assert info["b"]["theta_opp"] == pytest.approx(theta_a, abs=1e-9)
        assert info["a"]["distance"] == pytest.approx(5.0, abs=1e-9)
        assert info["b"]["distance"] == pytest.approx(5.0, abs=1e-9)
    assert not term["a"] and not trunc["a"]


def test_attack_angle_is_pi_when_facing_away():
    env, _, infos = place({"a": (-8.0, -8.0), "b": (-3.0, -8.0)}, headings={"a": (-1.0, 0.0), "b": (0.0, 1.0)})
    assert infos["a"]["theta_self"] == pytest.approx(math.pi, abs=1e-9)
    assert infos["b"]["theta_self"] == pytest.approx(math.pi / 2, abs=1e-9)


# --- line of sight and firing (docs/model.md §1.4) -----------------------------------------------

def test_line_of_sight_blocked_by_an_obstacle():
    # The segment (-6, 1) -> (0, 1) crosses O1 = [-5, -1] x [-2, 4].
    env, _, infos = place({"a": (-6.0, 1.0), "b": (0.0, 1.0)})
    assert infos["a"]["line_of_sight"] is False and infos["b"]["line_of_sight"] is False


def test_line_of_sight_clear():
    env, _, infos = place({"a": (-8.0, -8.0), "b": (-8.0, -3.0)})
    assert infos["a"]["line_of_sight"] is True and infos["b"]["line_of_sight"] is True


def test_obstacle_blocks_a_shot_within_range_and_angle():
    # a = (-5.5, 3), b = (-3, 4.5): d = sqrt(2.5^2 + 1.5^2) = sqrt(8.5) ~ 2.915 <= 3, and the
    # segment enters O1 at x = -5, y = 3 + 0.2 * 1.5 = 3.3 < 4. a aims straight at b.
    pa, pb = (-5.5, 3.0), (-3.0, 4.5)
    ha = unit(pb[0] - pa[0], pb[1] - pa[1])
    env, _, _ = place({"a": pa, "b": pb}, headings={"a": ha, "b": ha})
    _, rewards, term, trunc, infos = act(env)
    assert infos["a"]["distance"] == pytest.approx(math.sqrt(8.5), abs=1e-9)
    assert infos["a"]["theta_self"] == pytest.approx(0.0, abs=1e-7)
    assert infos["a"]["line_of_sight"] is False
    assert infos["a"]["can_fire"] is False
    assert not term["a"] and not trunc["a"] and infos["a"]["outcome"] == Outcome.NONE
    assert infos["a"]["reward_terminal"] == 0.0


@pytest.mark.parametrize("obstacles", [OBSTACLES, ((-3.3, -0.7, -2.9, 4.1), (0.7, 3.3, -4.1, 2.9))],
                         ids=["default", "fractional"])
def test_line_of_sight_is_pymunks_segment_query(obstacles):
    """The verdicts taken without pymunk are pymunk's, on random segments and on the hard ones:
    through corners, along edges, from an edge, very short; the unsure ones are left to pymunk."""
    from duel2d.physics import LINE_OF_SIGHT_FILTER, SIGHT_MARGIN, _sight_verdict, build_space, line_of_sight

    space, _ = build_space(DuelConfig(obstacles=obstacles), 2)
    corners = [(x, y) for box in obstacles for x in box[:2] for y in box[2:]]
    rng = np.random.default_rng(0)
    decided = 0
    for k in range(20_000):
        ax, ay, bx, by = rng.uniform(-HALF, HALF, 4)
        box = obstacles[k % 2]
        if k % 5 == 1:  # on the line through a corner
            cx, cy = corners[k % 8]
            t = rng.uniform(-2.0, 2.0)
            ax, ay = cx + (cx - bx) * t, cy + (cy - by) * t
        elif k % 5 == 2:  # along (or within a hair of) an edge
            ay = box[2] if k % 4 < 2 else box[3]
            by = ay + rng.choice([0.0, 1e-9, -1e-9, 1e-7, 3e-6])
        elif k % 5 == 3:  # from an edge
            ax, ay = box[0] + rng.choice([0.0, 1e-7, -1e-7]), rng.uniform(box[2], box[3])
        elif k % 5 == 4:  # short
            bx, by = ax + rng.normal() * 1e-3, ay + rng.normal() * 1e-3
        expected = space.segment_query_first((ax, ay), (bx, by), 0.0, LINE_OF_SIGHT_FILTER) is None
        verdict = _sight_verdict(ax, ay, bx, by, obstacles, SIGHT_MARGIN)
        assert verdict in (None, expected), (ax, ay, bx, by)
        assert line_of_sight(space, obstacles, (ax, ay), (bx, by)) is expected
        decided += verdict is not None
    assert decided > 10_000  # most are decided without pymunk


def _duel(pa, ha, pb, hb, **overrides):
    """Agents at rest with the given headings: one zero-action step decides the shot."""
    env, *_ = place({"a": pa, "b": pb}, headings={"a": ha, "b": hb}, **overrides)
    return env, act(env)


def test_a_alone_can_fire_and_wins():
    # a at (-8, -8) faces b at (-8, -6) (theta_a = 0); b faces away (theta_b = pi); d = 2.
    env, (_, rewards, term, trunc, infos) = _duel((-8.0, -8.0), (0.0, 1.0), (-8.0, -6.0), (0.0, 1.0))
    shaping = expected_shaping(1.0, -1.0, 2.0)   # r_ang = 1: 0.02 + 0.03 exp(-1.125)
    assert shaping == pytest.approx(0.02 + 0.03 * math.exp(-1.125))
    assert infos["a"]["can_fire"] is True and infos["b"]["can_fire"] is False
    assert rewards["a"] == pytest.approx(WIN + shaping, abs=1e-12)
    assert rewards["b"] == pytest.approx(-WIN - shaping, abs=1e-12)
    assert term == {"a": True, "b": True} and trunc == {"a": False, "b": False}
    assert infos["a"]["outcome"] == Outcome.WIN and infos["b"]["outcome"] == Outcome.LOSS
    assert env.last_outcome == {"a": "win", "b": "lose"}
    assert infos["a"]["reward_terminal"] == WIN and infos["b"]["reward_terminal"] == -WIN
    assert env.agents == []


def test_b_alone_can_fire_and_wins():
    # Mirror roles: b at (5, 7.5) faces a at (5, 5) at d = 2.5 (theta_b = 0); a faces +x (theta_a = pi/2).
    env, (_, rewards, term, trunc, infos) = _duel((5.0, 5.0), (1.0, 0.0), (5.0, 7.5), (0.0, -1.0))
    shaping_a = expected_shaping(0.0, 1.0, 2.5)  # r_ang = -1/2
    assert infos["b"]["can_fire"] is True and infos["a"]["can_fire"] is False
    assert rewards["b"] == pytest.approx(WIN - shaping_a, abs=1e-12)
    assert rewards["a"] == pytest.approx(-WIN + shaping_a, abs=1e-12)
    assert term["a"] and term["b"] and not trunc["a"] and not trunc["b"]
    assert infos["b"]["outcome"] == Outcome.WIN and infos["a"]["outcome"] == Outcome.LOSS
    assert env.last_outcome == {"a": "lose", "b": "win"}


def test_both_can_fire_is_a_terminated_draw():
    env, (_, rewards, term, trunc, infos) = _duel((-8.0, -8.0), (0.0, 1.0), (-8.0, -6.0), (0.0, -1.0))
    # r_ang = (1 - 1)/2 = 0, no terminal reward.
    assert rewards == {"a": pytest.approx(0.0, abs=1e-12), "b": pytest.approx(0.0, abs=1e-12)}
    assert term == {"a": True, "b": True} and trunc == {"a": False, "b": False}
    assert infos["a"]["outcome"] == Outcome.DRAW and infos["b"]["outcome"] == Outcome.DRAW
    assert env.last_outcome == {"a": "draw", "b": "draw"}
    assert infos["a"]["reward_terminal"] == 0.0
    assert env.agents == []


@pytest.mark.parametrize("degrees,fires", [(29.0, True), (31.0, False)])
def test_weapon_half_angle(degrees, fires):
    t = math.radians(degrees)
    # b sits 2 m straight above a; a's heading is t off the line a -> b.
    env, (_, _, term, _, infos) = _duel((-8.0, -8.0), (math.sin(t), math.cos(t)), (-8.0, -6.0), (0.0, 1.0))
    assert infos["a"]["theta_self"] == pytest.approx(t, abs=1e-9)
    assert infos["a"]["can_fire"] is fires
    assert term["a"] is fires


@pytest.mark.parametrize("d,fires", [(D_MAX - 0.01, True), (D_MAX + 0.01, False)])
def test_weapon_range(d, fires):
    env, (_, _, term, _, infos) = _duel((-8.0, -8.0), (0.0, 1.0), (-8.0, -8.0 + d), (0.0, 1.0))
    assert infos["a"]["distance"] == pytest.approx(d, abs=1e-9)
    assert infos["a"]["can_fire"] is fires
    assert term["a"] is fires


def test_firing_is_checked_after_the_motion():
    # At reset a is 3.1 m from b (out of range); it flies 0.2 m toward b in the step: d = 2.9.
    env, _, infos0 = place({"a": (-8.0, -8.0), "b": (-8.0, -4.9)}, velocities={"a": (0.0, 2.0)},
                           headings={"a": (0.0, 1.0), "b": (0.0, 1.0)})
    assert infos0["a"]["can_fire"] is False
    _, _, term, _, infos = act(env)
    assert infos["a"]["distance"] == pytest.approx(2.9, abs=1e-9)
    assert term["a"] and infos["a"]["outcome"] == Outcome.WIN


def test_outcome_follows_who_fired_even_with_zero_win_reward():
    # win_reward = 0 is allowed (range [0, inf)); a alone can fire, so a wins (docs/model.md §1.4):
    # the outcome is decided by who can fire, not by the sign of the terminal reward.
    env, (_, rewards, term, _, infos) = _duel((-8.0, -8.0), (0.0, 1.0), (-8.0, -6.0), (0.0, 1.0), win_reward=0.0)
    assert infos["a"]["can_fire"] is True and infos["b"]["can_fire"] is False and term["a"]
    assert rewards["a"] == pytest.approx(expected_shaping(1.0, -1.0, 2.0), abs=1e-12)
    assert infos["a"]["outcome"] == Outcome.WIN and infos["b"]["outcome"] == Outcome.LOSS


def test_a_shot_on_the_last_step_terminates_and_does_not_truncate():
    env, (_, _, term, trunc, infos) = _duel((-8.0, -8.0), (0.0, 1.0), (-8.0, -6.0), (0.0, 1.0), max_cycles=1)
    assert term == {"a": True, "b": True} and trunc == {"a": False, "b": False}
    assert infos["a"]["outcome"] == Outcome.WIN


def test_time_out_is_a_truncated_draw():
    env, *_ = place({"a": FAR["sw"], "b": FAR["ne"]}, max_cycles=3)
    for step in range(1, 4):
        _, rewards, term, trunc, infos = act(env)
        assert term == {"a": False, "b": False}
        assert trunc == {"a": step == 3, "b": step == 3}
        if step < 3:
            assert infos["a"]["outcome"] == Outcome.NONE and env.agents == ["a", "b"]
            assert env.last_outcome is None  # no episode has ended yet
    assert infos["a"]["outcome"] == Outcome.DRAW and infos["b"]["outcome"] == Outcome.DRAW
    assert env.last_outcome == {"a": "draw", "b": "draw"}
    assert infos["a"]["reward_terminal"] == 0.0
    assert env.agents == []
    with pytest.raises(ValueError):
        act(env)


def test_step_after_the_end_raises():
    env, _ = _duel((-8.0, -8.0), (0.0, 1.0), (-8.0, -6.0), (0.0, 1.0))
    assert env.agents == []
    with pytest.raises(ValueError):
        act(env)


# --- rewards (docs/model.md §1.5) ---------------------------------------------------------------

@pytest.mark.parametrize("pa,ha,pb,hb", [
    ((-8.0, -8.0), unit(1.0, 1.0), (-8.0, -3.0), (0.6, -0.8)),   # d = 5
    ((-8.0, -8.0), (1.0, 0.0), (-4.5, -8.0), (0.0, 1.0)),        # d = 3.5 = d_safe: w = 1
    ((6.0, -8.0), (-0.8, 0.6), (6.0, -4.0), (-1.0, 0.0)),        # d = 4
    ((-8.0, 7.0), (0.0, -1.0), (-8.0, -1.0), (1.0, 0.0)),        # d = 8, a faces b (out of range)
])
def test_shaping_reward_matches_the_formula(pa, ha, pb, hb):
    env, *_ = place({"a": pa, "b": pb}, headings={"a": ha, "b": hb})
    _, rewards, term, _, infos = act(env)
    assert not term["a"]
    d = math.dist(pa, pb)
    to_b = np.subtract(pb, pa) / d
    cos_a = float(np.dot(ha, to_b))
    cos_b = float(np.dot(hb, -to_b))
    r_ang = (cos_a - cos_b) / 2.0
    w = math.exp(-((d - 3.5) ** 2) / (2.0 * 1.0 ** 2))
    r_shape = 0.02 * r_ang + 0.03 * w * r_ang
    assert infos["a"]["reward_shaping"] == pytest.approx(r_shape, abs=1e-12)
    assert infos["b"]["reward_shaping"] == pytest.approx(-r_shape, abs=1e-12)
    assert infos["a"]["reward_terminal"] == 0.0 and infos["b"]["reward_terminal"] == 0.0
    assert rewards["a"] == pytest.approx(infos["a"]["reward_shaping"] + infos["a"]["reward_terminal"], abs=1e-15)
    assert rewards["b"] == -rewards["a"]


def test_distance_window_peaks_at_d_safe():
    # Same angles (r_ang = (1 - 0)/2 = 1/2), two distances: w(3.5) = 1 and w(5.5) = exp(-2).
    rewards = {}
    for d in (3.5, 5.5):
        env, *_ = place({"a": (-8.0, -8.0), "b": (-8.0, -8.0 + d)}, headings={"a": (0.0, 1.0), "b": (1.0, 0.0)})
        rewards[d] = act(env)[1]["a"]
    assert rewards[3.5] == pytest.approx(0.02 * 0.5 + 0.03 * 1.0 * 0.5, abs=1e-12)
    assert rewards[5.5] == pytest.approx(0.02 * 0.5 + 0.03 * math.exp(-2.0) * 0.5, abs=1e-12)


def test_winning_reward_splits_into_terminal_and_shaping():
    # a faces b (theta_a = 0), b faces +x (theta_b = pi/2), d = 2.5: r_ang = 1/2, w = exp(-0.5).
    env, (_, rewards, _, _, infos) = _duel((-8.0, -8.0), (0.0, 1.0), (-8.0, -5.5), (1.0, 0.0))
    shaping = 0.02 * 0.5 + 0.03 * math.exp(-0.5) * 0.5
    assert infos["a"]["reward_shaping"] == pytest.approx(shaping, abs=1e-12)
    assert infos["a"]["reward_terminal"] == WIN
    assert rewards["a"] == pytest.approx(WIN + shaping, abs=1e-12)
    assert rewards["b"] == pytest.approx(-(WIN + shaping), abs=1e-12)
    assert infos["b"]["reward_shaping"] == pytest.approx(-shaping, abs=1e-12)
