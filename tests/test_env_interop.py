"""duel_v0 next to the rest of the stack: DuelVectorEnv against the parallel env, SuperSuit +
Stable-Baselines3, SuperSuit's frame_skip, TorchRL (when installed: the ``test`` extra), RLlib's
render call, and rendering with matplotlib / Pillow."""

from __future__ import annotations

import pickle
import sys
import warnings

import cloudpickle
import numpy as np
import pytest
from conftest import act, place

from duel2d import DuelConfig, DuelVectorEnv, Outcome, duel_v0, save_gif

# duel_v0's Outcome code of a finished episode -> the vector env's signed result (+1 / -1 / 0).
OUTCOME = {Outcome.WIN: 1, Outcome.LOSS: -1, Outcome.DRAW: 0}
# Long range and a wide cone: many more episodes end in a shot (wins, losses and draws).
TRIGGER_HAPPY = DuelConfig(d_max=9.0, phi_max=50.0, max_cycles=120)


def vector_actions(rng, n):
    """Own-frame actions (n, 2, 2), spread past the box [-2, 2] so the clipping is exercised."""
    return rng.uniform(-3.5, 3.5, (n, 2, 2)).astype(np.float32)


# --- DuelVectorEnv == parallel_env step for step: a World of n arenas against n SingleWorlds ------
# (to rounding: the one computes with numpy, the other with the math module, duel2d.world)

# A large heading_eps makes the "keep the heading" branch common, also right after bounces.
SLUGGISH_HEADING = DuelConfig(heading_eps=0.5, phi_max=60.0, d_max=8.0)


@pytest.mark.parametrize("config,n,steps", [(DuelConfig(), 4, 1000), (TRIGGER_HAPPY, 4, 1000), (TRIGGER_HAPPY, 16, 250),
                                            (SLUGGISH_HEADING, 8, 400)],
                         ids=["default", "trigger-happy", "trigger-happy-16-arenas", "sluggish-heading"])
def test_vector_env_matches_parallel_env_step_for_step(config, n, steps):
    seed = 100
    vec = DuelVectorEnv(n, config=config, seed=seed)
    vec_obs, _ = vec.reset()
    envs = [duel_v0.parallel_env(config=config) for _ in range(n)]
    par_obs = [env.reset(seed=seed + i)[0] for i, env in enumerate(envs)]
    for i in range(n):
        np.testing.assert_allclose(vec_obs[i], [par_obs[i]["a"], par_obs[i]["b"]], atol=1e-6)
    rng = np.random.default_rng(0)
    lengths = [0] * n
    outcomes = {-1: 0, 0: 0, 1: 0}
    endings = 0
    for t in range(steps):
        actions = vector_actions(rng, n)
        vec_obs, vec_rew, vec_term, vec_trunc, vec_info = vec.step(actions)
        for i, env in enumerate(envs):
            obs, rew, term, trunc, info = env.step({"a": actions[i, 0], "b": actions[i, 1]})
            lengths[i] += 1
            where = f"arena {i}, step {t}"
            np.testing.assert_allclose(vec_rew[i], [rew["a"], rew["b"]], atol=1e-9, err_msg=where)
            np.testing.assert_allclose(vec_info["reward_shaping"][i],
                                       [info["a"]["reward_shaping"], info["b"]["reward_shaping"]], atol=1e-9)
            np.testing.assert_array_equal(vec_info["reward_terminal"][i],
                                          [info["a"]["reward_terminal"], info["b"]["reward_terminal"]])
            assert vec_term[i] == term["a"] == term["b"], where
            assert vec_trunc[i] == trunc["a"] == trunc["b"], where
            final = [obs["a"], obs["b"]]
            if term["a"] or trunc["a"]:
                endings += 1
                np.testing.assert_allclose(vec_info["final_observation"][i], final, atol=1e-6, err_msg=where)
                assert list(vec_info["outcome"][i]) == [OUTCOME[info["a"]["outcome"]],
                                                        OUTCOME[info["b"]["outcome"]]], where
                assert vec_info["episode_length"][i] == lengths[i], where
                outcomes[OUTCOME[info["a"]["outcome"]]] += 1
                obs, _ = env.reset()  # no seed: the arena's stream goes on
                lengths[i] = 0
            np.testing.assert_allclose(vec_obs[i], [obs["a"], obs["b"]], atol=1e-6, err_msg=where)
    assert endings >= n  # every arena played more than one episode on average
    if config is TRIGGER_HAPPY:
        assert outcomes[1] + outcomes[-1] > 0, outcomes   # some episodes ended in a shot
        if steps >= 1000:
            assert outcomes[1] > 0 and outcomes[-1] > 0, outcomes   # both seats won some


def test_vector_env_outcome_follows_who_fired_even_with_zero_win_reward():
    # With win_reward = 0 a shot by one seat is still a win for it (+1) and a loss for the other.
    config = DuelConfig(win_reward=0.0, d_max=9.0, phi_max=50.0, max_cycles=120)
    vec = DuelVectorEnv(4, config=config, seed=0)
    envs = [duel_v0.parallel_env(config=config) for _ in range(4)]
    for i, env in enumerate(envs):
        env.reset(seed=i)
    vec.reset()
    rng = np.random.default_rng(1)
    decisive = 0
    for _ in range(600):
        actions = vector_actions(rng, 4)
        _, _, term, trunc, info = vec.step(actions)
        for i, env in enumerate(envs):
            _, _, _, _, pinfo = env.step({"a": actions[i, 0], "b": actions[i, 1]})
            if term[i] or trunc[i]:
                can = (pinfo["a"]["can_fire"], pinfo["b"]["can_fire"])
                expected = 0 if can[0] == can[1] else (1 if can[0] else -1)
                decisive += expected != 0
                assert list(info["outcome"][i]) == [expected, -expected]
                env.reset()
    assert decisive > 0


def test_vector_env_reset_with_seed_reseeds_every_arena():
    vec = DuelVectorEnv(3, seed=5)
    first, _ = vec.reset()
    vec.step(np.zeros((3, 2, 2)))
    again, _ = vec.reset(seed=5)
    np.testing.assert_array_equal(first, again)
    other, _ = vec.reset(seed=6)
    # Arena i with seed 6 is arena i + 1 with seed 5.
    np.testing.assert_array_equal(other[:2], first[1:])


def _vector_trace(seed, steps=600, n=3):
    vec = DuelVectorEnv(n, config=TRIGGER_HAPPY, seed=seed)
    trace = [vec.reset()[0]]
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        obs, rew, term, trunc, info = vec.step(vector_actions(rng, n))
        trace += [obs, rew, term, trunc] + [info[k] for k in sorted(info)]
    return trace


def test_vector_env_is_deterministic():
    t1, t2 = _vector_trace(8), _vector_trace(8)
    assert len(t1) == len(t2)
    for x1, x2 in zip(t1, t2):
        np.testing.assert_array_equal(x1, x2)


@pytest.mark.parametrize("dumps,loads", [(pickle.dumps, pickle.loads), (cloudpickle.dumps, cloudpickle.loads)],
                         ids=["pickle", "cloudpickle"])
def test_pickled_vector_env_continues_identically(dumps, loads):
    vec = DuelVectorEnv(3, seed=2)
    vec.reset()
    rng = np.random.default_rng(1)
    for _ in range(25):
        vec.step(vector_actions(rng, 3))
    # Arena 1, seat a: 0.5 m from the right wall, flying into it at v_max.
    vec.positions[1, 0], vec.velocities[1, 0] = (9.3, 0.0), (2.0, 0.0)
    clone = loads(dumps(vec))
    still = np.zeros((3, 2, 2))
    for _ in range(4):  # 9.5, 9.7, then the bounce at 9.8
        vec.step(still), clone.step(still)
    assert clone.positions[1, 0, 0] <= 10.0 - 0.2 + 1e-6 and clone.velocities[1, 0, 0] < 0.0
    r1, r2 = np.random.default_rng(4), np.random.default_rng(4)
    for _ in range(400):
        out1, out2 = vec.step(vector_actions(r1, 3)), clone.step(vector_actions(r2, 3))
        for x1, x2 in zip(out1[:4], out2[:4]):
            np.testing.assert_array_equal(x1, x2)


def test_vector_env_refuses_bad_actions():
    vec = DuelVectorEnv(2, seed=0)
    with pytest.raises(ValueError):
        vec.step(np.zeros((2, 2, 2)))  # before reset
    vec.reset()
    with pytest.raises(ValueError):
        vec.step(np.zeros((2, 2)))
    bad = np.zeros((2, 2, 2))
    bad[1, 1, 0] = np.nan
    with pytest.raises(ValueError, match="'b'"):
        vec.step(bad)


# --- SuperSuit + Stable-Baselines3 -------------------------------------------------------

def make_sb3_vec_env(seed):
    """The seeded SuperSuit pipeline (the snippet of docs/libraries.md).

    SuperSuit 3.11's ConcatVecEnv has no ``seed()``, so ``PPO(seed=...)`` (which calls
    ``env.seed``) fails; instead seed the copies once through the inner vector env's
    ``reset(seed=...)`` (copy k gets seed + k), and seed torch / numpy / random with
    ``set_random_seed``. PPO's own later ``reset()`` calls then continue the seeded streams.
    """
    import supersuit as ss
    from stable_baselines3.common.utils import set_random_seed

    vec = ss.pettingzoo_env_to_vec_env_v1(duel_v0.parallel_env())
    vec = ss.concat_vec_envs_v1(vec, 2, num_cpus=0, base_class="stable_baselines3")
    vec.venv.reset(seed=seed)
    set_random_seed(seed)
    return vec


def train_ppo(seed, total_timesteps=1024):
    import torch
    from stable_baselines3 import PPO

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        vec = make_sb3_vec_env(seed)
        model = PPO("MlpPolicy", vec, n_steps=64, batch_size=64, n_epochs=2,
                    policy_kwargs={"net_arch": [16, 16]}, device="cpu", verbose=0)
        model.learn(total_timesteps=total_timesteps)
        vec.close()
        return [p.detach().clone() for p in model.policy.parameters()], model.num_timesteps
    finally:
        torch.set_num_threads(threads)


def test_supersuit_vector_env_shapes():
    vec = make_sb3_vec_env(0)
    assert vec.num_envs == 4  # 2 copies x 2 seats
    obs = vec.reset()
    assert obs.shape == (4, 28)
    obs, rewards, dones, infos = vec.step(np.zeros((4, 2), np.float32))
    assert obs.shape == (4, 28) and rewards.shape == (4,) and dones.shape == (4,)
    # Seat b's reward is the negative of seat a's in each copy.
    np.testing.assert_allclose(rewards[0::2], -rewards[1::2])


def test_ppo_trains_on_the_supersuit_vector_env():
    params, steps = train_ppo(0)
    assert steps >= 1000
    assert all(np.isfinite(p.numpy()).all() for p in params)


def test_seeded_ppo_runs_are_identical():
    p1, _ = train_ppo(7)
    p2, _ = train_ppo(7)
    for a, b in zip(p1, p2):
        np.testing.assert_array_equal(a.numpy(), b.numpy())
    p3, _ = train_ppo(8)
    assert any(not np.array_equal(a.numpy(), c.numpy()) for a, c in zip(p1, p3))


def test_supersuit_copies_are_seeded_by_the_reset():
    o1, o2 = make_sb3_vec_env(3).reset(), make_sb3_vec_env(3).reset()
    np.testing.assert_array_equal(o1, o2)
    assert not np.array_equal(o1, make_sb3_vec_env(4).reset())


# --- SuperSuit's frame_skip, TorchRL, RLlib's render call -------------------------------------

@pytest.mark.parametrize("num_frames", [3, (2, 5)], ids=["fixed", "drawn"])
def test_supersuit_frame_skip(num_frames):
    import supersuit as ss

    def trace(seed):
        env = ss.frame_skip_v0(duel_v0.parallel_env(config=TRIGGER_HAPPY), num_frames)
        env.reset(seed=seed)
        rng, out, counts = np.random.default_rng(seed), [], []
        for _ in range(120):
            if not env.agents:
                env.reset()
            before = env.unwrapped.world.steps
            observations, rewards, term, trunc, infos = env.step({a: rng.uniform(-2, 2, 2) for a in ("a", "b")})
            counts.append(env.unwrapped.world.steps - before if not (term["a"] or trunc["a"]) else None)
            out.append((observations["a"], rewards["a"], infos["a"]["outcome"]))
        return out, counts

    out, counts = trace(4)
    low, high = (num_frames, num_frames) if isinstance(num_frames, int) else num_frames
    skipped = [c for c in counts if c is not None]
    assert skipped and all(low <= c <= high for c in skipped)
    if low != high:
        assert len(set(skipped)) > 1  # drawn from the env's np_random
    again, _ = trace(4)  # seeded by reset(seed=...): the same draws
    for (o1, r1, c1), (o2, r2, c2) in zip(out, again):
        np.testing.assert_array_equal(o1, o2)
        assert r1 == r2 and c1 == c2


def test_render_accepts_and_ignores_a_positional_mode():
    # RLlib's ParallelPettingZooEnv calls env.render(render_mode).
    env, *_ = place({"a": (-8.0, -8.0), "b": (8.0, 8.0)}, render_mode="rgb_array")
    np.testing.assert_array_equal(env.render("rgb_array"), env.render())
    np.testing.assert_array_equal(env.render("human"), env.render())  # ignored: the env's own mode draws
    env.close()
    quiet, *_ = place({"a": (-8.0, -8.0), "b": (8.0, 8.0)})
    assert quiet.render("rgb_array") is None


@pytest.fixture(scope="module")
def torchrl_modules():
    pytest.importorskip("tensordict")
    torchrl_envs = pytest.importorskip("torchrl.envs")
    from torchrl.envs.utils import MarlGroupMapType, check_env_specs
    return torchrl_envs.PettingZooWrapper, MarlGroupMapType, check_env_specs


@pytest.mark.parametrize("group_map", ["ALL_IN_ONE_GROUP", "ONE_GROUP_PER_AGENT"])
def test_torchrl_rollout_across_episode_ends(torchrl_modules, group_map):
    import warnings

    import torch

    PettingZooWrapper, MarlGroupMapType, check_env_specs = torchrl_modules
    torch.manual_seed(0)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="PettingZoo in TorchRL is tested using version")
        env = PettingZooWrapper(env=duel_v0.parallel_env(config=TRIGGER_HAPPY), seed=0,
                                group_map=getattr(MarlGroupMapType, group_map))
    check_env_specs(env)
    # Through many episode ends: the env resets itself and every info key is stacked step after step.
    rollout = env.rollout(1500, break_when_any_done=False)
    assert rollout.batch_size == torch.Size([1500])
    groups = {"ALL_IN_ONE_GROUP": [("agents", 0), ("agents", 1)], "ONE_GROUP_PER_AGENT": [("a", 0), ("b", 0)]}
    (group_a, index_a), (group_b, index_b) = groups[group_map]
    outcome_a = rollout["next", group_a, "info", "outcome"][:, index_a]
    outcome_b = rollout["next", group_b, "info", "outcome"][:, index_b]
    # TorchRL stacks every info field as float32, bools and int codes too (docs/libraries.md: cast before comparing).
    assert {rollout["next", group_a, "info", key].dtype for key in ("outcome", "can_fire")} == {torch.float32}
    outcome_a, outcome_b = outcome_a.long(), outcome_b.long()
    done = rollout["next", "done"].reshape(-1)
    assert done.sum() >= 10  # max_cycles = 120: at least 12 episodes ended
    assert set(outcome_a[done].tolist()) <= {int(Outcome.WIN), int(Outcome.LOSS), int(Outcome.DRAW)}
    assert (outcome_a[~done] == int(Outcome.NONE)).all()
    opposite = {int(o): int(o.opposite) for o in Outcome}
    assert outcome_b.tolist() == [opposite[int(c)] for c in outcome_a.tolist()]
    assert {int(c) for c in outcome_a[done].tolist()} & {int(Outcome.WIN), int(Outcome.LOSS)}  # some shots
    # The step after an ending starts a new episode: its info is reset's (outcome NONE).
    assert (rollout[group_a, "info", "outcome"][1:][done[:-1]] == int(Outcome.NONE)).all()


# --- rendering -----------------------------------------------------------------------------

def test_rgb_array_frames_are_uint8_images_that_change_when_agents_move():
    env, *_ = place({"a": (-8.0, -8.0), "b": (8.0, 8.0)}, render_mode="rgb_array",
                    velocities={"a": (2.0, 0.0), "b": (0.0, -2.0)})
    first = env.render()
    assert first.ndim == 3 and first.shape[2] == 3 and first.dtype == np.uint8
    assert first.shape[0] > 50 and first.shape[1] > 50
    np.testing.assert_array_equal(env.render(), first)  # same state, same frame
    for _ in range(5):
        act(env)
    moved = env.render()
    assert moved.shape == first.shape
    assert (moved != first).any(axis=2).sum() > 20
    env.close()


def test_render_mode_none_returns_none():
    env, *_ = place({"a": (-8.0, -8.0), "b": (8.0, 8.0)})
    assert env.render() is None


def play_in_human_mode(frames=4):
    """An episode's first frames in render_mode="human" (reset and each step draw one); the warnings raised."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env, *_ = place({"a": (-8.0, -8.0), "b": (8.0, 8.0)}, render_mode="human")
        for _ in range(frames - 1):
            act(env)
        assert env.render() is None
        env.close()
    return caught


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="DISPLAY and WAYLAND_DISPLAY name a Linux display")
def test_human_mode_without_a_display_warns_once_and_plays_on(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    caught = play_in_human_mode()
    assert len(caught) == 1
    assert "no display" in str(caught[0].message) and "rgb_array" in str(caught[0].message)


def test_human_mode_on_matplotlibs_agg_backend_warns_once_not_every_frame(monkeypatch):
    import matplotlib.pyplot as plt

    if plt.get_backend().lower() != "agg":
        pytest.skip(f"matplotlib's backend here is {plt.get_backend()}, which can open a window")
    monkeypatch.setenv("DISPLAY", ":0")  # a display, but a backend that opens no window on it
    caught = play_in_human_mode()
    assert len(caught) == 1 and "agg" in str(caught[0].message)


def test_observations_do_not_depend_on_render_mode():
    envs = [duel_v0.parallel_env(render_mode=mode, config=TRIGGER_HAPPY) for mode in (None, "rgb_array")]
    outs = [env.reset(seed=9)[0] for env in envs]
    np.testing.assert_array_equal(outs[0]["a"], outs[1]["a"])
    rng = np.random.default_rng(2)
    for _ in range(60):
        actions = {"a": rng.uniform(-2, 2, 2), "b": rng.uniform(-2, 2, 2)}
        outs = []
        for env in envs:
            if not env.agents:
                env.reset()
            outs.append(env.step(actions))
            env.render()
        for agent in ("a", "b"):
            np.testing.assert_array_equal(outs[0][0][agent], outs[1][0][agent])
            assert outs[0][1][agent] == outs[1][1][agent]
    envs[1].close()


def test_save_gif_writes_a_gif_with_every_frame(tmp_path):
    from PIL import Image

    env, *_ = place({"a": (-8.0, -8.0), "b": (8.0, 8.0)}, render_mode="rgb_array",
                    velocities={"a": (2.0, 0.0), "b": (0.0, -2.0)})
    frames = [env.render()]
    for _ in range(4):
        act(env, (2.0, 2.0), (2.0, 0.0))
        frames.append(env.render())
    path = save_gif(frames, tmp_path / "x.gif", fps=5)
    assert path == tmp_path / "x.gif" and path.exists()
    with Image.open(path) as image:
        assert image.format == "GIF"
        assert image.n_frames == len(frames)
        assert image.size == (frames[0].shape[1], frames[0].shape[0])


def test_save_gif_refuses_no_frames(tmp_path):
    with pytest.raises(ValueError):
        save_gif([], tmp_path / "empty.gif")
