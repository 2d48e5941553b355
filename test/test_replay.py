"""The replay scenario: recorded pedestrians (ETH/UCY 4-column files) as CrowdSim's humans.

Synthetic recordings (written here) test the mechanics without the data; the tests on the real
scenes read data/ethucy/ (or $CROWDNAV_ETHUCY_DIR).
"""

import csv
from pathlib import Path
import json
import math
import re
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import crowdnav_dsrnn  # noqa: F401  (registers the CrowdNav-* ids)
from crowdnav_dsrnn.cli import main
from crowdnav_dsrnn.envs import REPLAY_ENV_IDS
from crowdnav_dsrnn.policies import make_baseline
from crowdnav_dsrnn.rl.networks import NetworkConfig
from crowdnav_dsrnn.rl.rollout import run_episodes
from crowdnav_dsrnn.sim.batch import BatchCrowdSim
from crowdnav_dsrnn.sim.config import load_sim_config
from crowdnav_dsrnn.sim.env import CrowdSimEnv
from crowdnav_dsrnn.sim.recordings import SCENES, ReplayConfig, read_recording, resolve_source
from crowdnav_dsrnn.sim.replay import ReplayCrowd, interpolate_track, replay_sim_config, sample_window

FOV360 = load_sim_config("fov360")
DT = FOV360.time_step


def test_the_scenes_ship_with_the_repository_and_the_variable_still_overrides(tmp_path, monkeypatch):
    """A fresh clone has every scene (data/ethucy/); $CROWDNAV_ETHUCY_DIR still moves the lookup."""
    from crowdnav_dsrnn.sim.recordings import DATA_DIR_ENV, DEFAULT_DATA_DIR

    assert DEFAULT_DATA_DIR == Path(__file__).resolve().parents[1] / "data" / "ethucy"
    for scene in SCENES:
        assert resolve_source(ReplayConfig(source=scene)).parent == DEFAULT_DATA_DIR
    monkeypatch.setenv(DATA_DIR_ENV, str(tmp_path))
    with pytest.raises(FileNotFoundError, match=str(tmp_path)):
        resolve_source(ReplayConfig(source="zara1"))


def write_recording(path, tracks, frame_id_step=10, first_frame=0):
    """A 4-column file from ``{ped_id: (first annotation step, [(x, y), ...])}``, sorted by frame,
    ids written as floats (as the community files do)."""
    rows = [(first_frame + (k0 + k) * frame_id_step, pid, x, y)
            for pid, (k0, points) in tracks.items() for k, (x, y) in enumerate(points)]
    rows.sort()
    path.write_text("".join(f"{f}\t{float(p)}\t{x}\t{y}\n" for f, p, x, y in rows))
    return path


def walker(k0, steps, start, velocity, frame_step=0.4):
    """Samples of a straight walk: ``steps`` annotation steps from ``start`` at ``velocity`` (m/s)."""
    return k0, [(start[0] + velocity[0] * frame_step * k, start[1] + velocity[1] * frame_step * k)
                for k in range(steps)]


@pytest.fixture
def street(tmp_path):
    """People walking both ways along x; person 1 leaves at 2.0 s, person 4 enters at 2.8 s."""
    return write_recording(tmp_path / "street.txt", {
        1: walker(0, 6, (-3.0, 1.0), (1.0, 0.0)),      # 0.0 .. 2.0 s
        2: walker(0, 40, (6.0, -1.0), (-1.0, 0.0)),    # 0.0 .. 15.6 s
        3: walker(0, 40, (-6.0, 0.0), (0.8, 0.0)),     # 0.0 .. 15.6 s
        4: walker(7, 20, (-4.0, 2.0), (1.2, 0.0)),     # 2.8 .. 10.4 s
    })


def street_config(path, **replay):
    return replay_sim_config(FOV360, ReplayConfig(source=str(path), **replay))


# -- interpolation and timing --------------------------------------------------------------


def test_interpolation_is_linear_between_samples_and_absent_outside():
    sample_time = np.array([0.0, 0.4, 0.8, 1.2])
    sample_pos = np.array([[0.0, 0.2], [0.4, -0.2], [0.8, 0.2], [1.2, -0.2]])  # a zigzag
    t = np.arange(-1, 7) * DT
    pos, present = interpolate_track(sample_time, sample_pos, t)
    np.testing.assert_array_equal(present, [False, True, True, True, True, True, False, False])
    np.testing.assert_allclose(pos[1], [0.0, 0.2])
    np.testing.assert_allclose(pos[2], [0.25, 0.2 - 0.4 * 0.25 / 0.4])  # 0.25 s: 5/8 of the way down
    np.testing.assert_allclose(pos[3], [0.5, -0.2 + 0.4 * 0.1 / 0.4])   # 0.5 s: a quarter back up
    np.testing.assert_allclose(pos[5], [1.0, 0.0])                      # 1.0 s: halfway between the last two
    np.testing.assert_array_equal(pos[~present], 0.0)


def test_window_samples_every_track_at_the_simulator_dt(street):
    rec = read_recording(street)
    times = np.arange(0, 13) * DT  # 0 .. 3 s
    pos, present = sample_window(rec, times, rec.num_slots)
    slot = dict(zip(rec.ped_id.astype(int), rec.slot))
    # Person 3 walks at 0.8 m/s from (-6, 0): exactly linear at every 0.25 s.
    np.testing.assert_allclose(pos[:, slot[3]], np.stack([-6.0 + 0.8 * times, np.zeros_like(times)], axis=1),
                               atol=1e-9)
    assert present[:, slot[3]].all()


def test_frame_ids_become_seconds_through_the_frame_step(tmp_path):
    tracks = {1: walker(0, 10, (0.0, 0.0), (1.0, 0.5))}
    every10 = read_recording(write_recording(tmp_path / "a.txt", tracks, 10, first_frame=780))
    every6 = read_recording(write_recording(tmp_path / "b.txt", tracks, 6, first_frame=780))
    np.testing.assert_allclose(every10.time, np.arange(10) * 0.4)  # 10 frames = one 0.4 s step
    np.testing.assert_allclose(every6.time, every10.time)           # 6 frames = one 0.4 s step
    assert every10.mean_speed() == pytest.approx(math.hypot(1.0, 0.5))
    slower = read_recording(tmp_path / "a.txt", frame_step=0.8)
    assert slower.mean_speed() == pytest.approx(math.hypot(1.0, 0.5) / 2)
    scaled = read_recording(tmp_path / "a.txt", scale=1.5, frame_id_step=10)
    np.testing.assert_allclose(scaled.position, every10.position * 1.5)
    assert scaled.mean_speed() == pytest.approx(1.5 * math.hypot(1.0, 0.5))


def test_a_skipped_step_splits_a_track(tmp_path):
    path = tmp_path / "gap.txt"
    path.write_text("0\t1\t0\t0\n10\t1\t0.4\t0\n40\t1\t1.6\t0\n50\t1\t2.0\t0\n")
    rec = read_recording(path)
    np.testing.assert_allclose(rec.start, [0.0, 1.6])
    np.testing.assert_allclose(rec.end, [0.4, 2.0])
    _, present = sample_window(rec, np.arange(9) * DT, rec.num_slots)
    np.testing.assert_array_equal(present.any(axis=1), [1, 1, 0, 0, 0, 0, 0, 1, 1])



def test_extended_tracks_walk_in_and_out_straight_on(street):
    """extend_tracks: person 4 (annotated 2.8 .. 10.4 s at 1.2 m/s) walks in 1.2 s earlier from
    1.44 m further back and on 1.2 s after; persons 2 and 3 (whole recording) gain nothing after
    15.6 s or before 0 s; person 1 (0 .. 2 s) only a tail."""
    plain = read_recording(street)
    longer = read_recording(street, extend=1.2)
    assert read_recording(street, extend=0.3).time.tolist() == plain.time.tolist()  # less than a step
    by_id = {int(i): p for p, i in enumerate(longer.ped_id)}
    start, end = longer.start, longer.end
    assert start[by_id[4]] == pytest.approx(2.8 - 1.2) and end[by_id[4]] == pytest.approx(10.4 + 1.2)
    assert start[by_id[1]] == pytest.approx(0.0) and end[by_id[1]] == pytest.approx(2.0 + 1.2)
    assert (start[by_id[2]], end[by_id[2]]) == pytest.approx((0.0, 15.6))
    rows = slice(longer.offsets[by_id[4]], longer.offsets[by_id[4] + 1])
    t, x = longer.time[rows], longer.position[rows]
    np.testing.assert_allclose(np.diff(t), 0.4)
    np.testing.assert_allclose(x, np.stack([-4.0 + 1.2 * (t - 2.8), np.full_like(t, 2.0)], axis=1), atol=1e-9)
    # Every annotated sample is kept as it was.
    kept = {(round(t, 6), *np.round(x, 6)) for t, x in zip(longer.time, longer.position)}
    assert all((round(t, 6), *np.round(x, 6)) in kept for t, x in zip(plain.time, plain.position))
    # Person 4's lead now overlaps person 1's extended tail: they get separate slots.
    assert longer.num_slots == 4 and longer.slot[by_id[4]] != longer.slot[by_id[1]]


def test_an_extension_never_puts_one_person_in_two_places(tmp_path):
    """A pedestrian who skipped frames (two tracks, 0.4 .. 1.2 s missing) is extended only up to the
    gap's midpoint from both sides; a one-sample track is not extended."""
    path = tmp_path / "gap.txt"
    path.write_text("0\t1\t0\t0\n10\t1\t0.4\t0\n40\t1\t1.6\t0\n50\t1\t2.0\t0\n"
                    "60\t2\t5\t5\n100\t3\t0\t3\n110\t3\t0\t2\n")
    rec = read_recording(path, extend=2.0)
    assert len(rec.start) == 4
    np.testing.assert_allclose(rec.start[:2], [0.0, 1.2])   # person 1's second track walks back to 1.2 s
    np.testing.assert_allclose(rec.end[:2], [0.8, 4.0])     # the first on to 0.8 s (midpoint 1.0 s), the second 2 s on
    assert rec.start[2] == rec.end[2] == pytest.approx(2.4)  # person 2: one sample, as annotated
    # Person 3 (4.0 .. 4.4 s at 2.5 m/s towards -y): 2 s back, none after the recording's last 4.4 s.
    np.testing.assert_allclose([rec.start[3], rec.end[3]], [2.0, 4.4])
    np.testing.assert_allclose(rec.position[rec.offsets[3]], [0.0, 8.0])
    with pytest.raises(ValueError, match="extend_tracks"):
        ReplayConfig(source=str(path), extend_tracks=-1.0)


def test_a_replay_with_extended_tracks_shows_people_earlier(street):
    plain, longer = street_config(street), street_config(street, extend_tracks=1.2)
    assert longer.replay.extend_tracks == 1.2 and longer.humans.max_humans == 4
    sims = [BatchCrowdSim(cfg, 1) for cfg in (plain, longer)]
    for sim in sims:
        sim.reset(seeds=[1000])
    assert sims[0].frames.window_start[0] == sims[1].frames.window_start[0]  # the same draw of the case
    present = [sim.frames.present[0].sum(axis=1) for sim in sims]  # people in the arena at each step
    assert (present[1] >= present[0]).all() and (present[1] > present[0]).any()

def test_eth_timing_pitfall_of_the_data_readme():
    """eth.txt at the benchmark's 0.4 s per 10 frames runs 10/6 too fast; eth_original.txt (6
    frames = 0.4 s) and eth.txt at 0.667 s walk at 1.38 m/s and agree in place and time."""
    original = read_recording(resolve_source(ReplayConfig(source="eth")))
    assert original.mean_speed() == pytest.approx(1.38, abs=0.01)
    community = resolve_source(ReplayConfig(source="eth")).with_name("eth.txt")
    with pytest.warns(UserWarning, match="frame step"):
        fast = read_recording(community, frame_step=0.4)
    assert fast.mean_speed() == pytest.approx(2.29, abs=0.01)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        real = read_recording(community, frame_step=0.4 * 10 / 6)
    assert real.mean_speed() == pytest.approx(1.38, abs=0.01)
    # Pedestrian 1 at the same instants in both files (the README: within 7 mm at shared frames).
    track_a, track_b = list(original.ped_id).index(1.0), list(real.ped_id).index(1.0)
    times = np.arange(0.0, min(original.end[track_a], real.end[track_b]) + 1e-9, 0.4 * 10 / 6)
    assert len(times) >= 3
    a, present_a = sample_window(original, times, original.num_slots)
    b, present_b = sample_window(real, times, real.num_slots)
    slot_a, slot_b = original.slot[track_a], real.slot[track_b]
    assert present_a[:, slot_a].all() and present_b[:, slot_b].all()
    np.testing.assert_allclose(a[:, slot_a], b[:, slot_b], atol=0.02)
    np.testing.assert_allclose(a[:, slot_a], fast.position[:len(times)], atol=0.02)  # same path, wrong clock


# -- people entering and leaving ----------------------------------------------------------------


def test_people_enter_and_leave_their_slots(street):
    cfg = street_config(street)
    rec = read_recording(street)
    slot = dict(zip(rec.ped_id.astype(int), rec.slot))
    assert cfg.humans.max_humans == rec.num_slots == 3
    assert slot[4] == slot[1]  # person 4 takes the slot person 1 left, after an empty step
    sim = BatchCrowdSim(cfg, 1)
    obs = sim.reset(seeds=[1000])
    case_t0 = sim.frames.window_start[0]
    counts, masks, dummy_rows = [], [], []
    for _ in range(40):
        counts.append(int(obs["num_humans"][0, 0]))
        masks.append(sim.state.human_present[0, slot[1]])
        dummy_rows.append(np.allclose(obs["spatial_edges"][0, slot[1]] + obs["robot_node"][0, :2],
                                      cfg.dummy_position, atol=1e-4))
        obs, *_ = sim.step(np.zeros((1, 2)))
    t = case_t0 + np.arange(40) * DT
    in_1 = t <= 2.0 + 1e-9
    in_4 = (t >= 2.8 - 1e-9) & (t <= 10.4 + 1e-9)
    np.testing.assert_array_equal(masks, in_1 | in_4)
    np.testing.assert_array_equal(counts, 2 + in_1 + in_4)
    # An empty slot shows the dummy position (the observation builder's rule for unseen humans).
    np.testing.assert_array_equal(dummy_rows, ~(in_1 | in_4))


def test_a_window_of_a_real_scene_has_a_varying_crowd():
    cfg = replay_sim_config(FOV360, ReplayConfig(source="zara1"))
    sim = BatchCrowdSim(cfg, 1)
    sim.reset(seeds=[1000])
    present = sim.frames.present[0]
    counts = present.sum(axis=1)
    assert counts.min() < counts.max()
    entered = present[1:] & ~present[:-1]
    left = present[:-1] & ~present[1:]
    assert entered.any() and left.any()


# -- test cases --------------------------------------------------------------------------------


def case_arrays(sim):
    return {k: v.copy() for k, v in sim.state_dict()["state"].items() if k != "rng"}, sim.frames.position.copy()


def test_a_case_is_defined_by_its_seed(street):
    cfg = street_config(street)
    seeds = [1000, 1001, 1002]
    a, b, single = BatchCrowdSim(cfg, 3), BatchCrowdSim(cfg, 3), BatchCrowdSim(cfg, 1)
    a.reset(seeds=seeds)
    b.reset(seeds=seeds)
    single.reset(seeds=[1001])
    actions = np.random.default_rng(0).uniform(-1, 1, (30, 3, 2))
    for step in actions:
        out_a, out_b = a.step(step), b.step(step)
        np.testing.assert_equal(out_a, out_b)
    np.testing.assert_equal(case_arrays(a), case_arrays(b))
    b.reset(seeds=seeds)
    np.testing.assert_array_equal(b.frames.position[1], single.frames.position[0])
    np.testing.assert_array_equal(b.state.robot_pos[1], single.state.robot_pos[0])
    assert not np.array_equal(b.state.robot_goal[0], b.state.robot_goal[1])


def test_gymnasium_two_run_determinism_and_check_env(street):
    cfg = street_config(street)

    def rollout(seed):
        env = CrowdSimEnv(cfg)
        obs, _ = env.reset(seed=seed)
        out = [obs]
        for a in np.random.default_rng(3).uniform(-1, 1, (60, 2)).astype(np.float32):
            obs, reward, terminated, truncated, info = env.step(a)
            out.append((obs, reward, terminated, truncated, info))
            if terminated or truncated:
                out.append(env.reset()[0])
        return out

    np.testing.assert_equal(rollout(7), rollout(7))
    assert not np.array_equal(rollout(7)[0]["robot_node"], rollout(8)[0]["robot_node"])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(CrowdSimEnv(cfg))
    accepted = ("infinity", "Not able to test alternative render modes")
    assert [str(w.message) for w in caught if not any(a in str(w.message) for a in accepted)] == []


def test_the_robot_path_crosses_the_main_flow(street):
    cfg = street_config(street)
    crowd = ReplayCrowd.from_sim_config(cfg)
    replay = cfg.replay
    for seed in range(1000, 1030):
        case = crowd.case(seed)
        np.testing.assert_allclose(np.abs(case.flow_axis), [1.0, 0.0], atol=1e-9)  # everybody walks along x
        path = case.robot_goal - case.robot_start
        assert np.linalg.norm(path) == pytest.approx(replay.crossing_length)
        angle = math.degrees(math.acos(abs(path @ case.flow_axis) / np.linalg.norm(path)))
        assert angle >= 90.0 - replay.crossing_jitter_deg - 1e-9
        middle = 0.5 * (case.robot_start + case.robot_goal)
        assert abs(middle @ case.flow_axis) <= replay.crossing_offset + 1e-9
        # Re-centred: the arena origin is the mean position of the window.
        assert np.allclose(case.position[case.present].mean(axis=0), 0.0, atol=1e-9)
        clearance = cfg.robot.radius + cfg.humans.radius + cfg.reward.discomfort_dist
        first = case.present[:5]
        assert (np.linalg.norm(case.position[:5] - case.robot_start, axis=-1)[first] >= clearance).all()


@pytest.mark.parametrize("scene", list(SCENES))
def test_each_scene_has_fixed_test_cases(scene):
    cfg = replay_sim_config(FOV360, ReplayConfig(source=scene))
    expected_slots = {"eth": 27, "hotel": 18, "univ": 52, "zara1": 20, "zara2": 20}  # the README's max simultaneous
    assert cfg.humans.max_humans == expected_slots[scene]
    first = {"eth": 147.2, "hotel": 113.2, "univ": 33.6, "zara1": 62.0, "zara2": 75.2}
    crowd, again = ReplayCrowd.from_sim_config(cfg), ReplayCrowd.from_sim_config(cfg)
    case = crowd.case(1000)
    assert case.window_start == pytest.approx(first[scene])
    np.testing.assert_array_equal(case.position, again.case(1000).position)
    for seed in (1000, 1001, 1002):
        c = crowd.case(seed)
        angle = math.degrees(math.acos(abs((c.robot_goal - c.robot_start) @ c.flow_axis) / 10.0))
        assert angle >= 70.0 - 1e-9
        assert c.present[0].any()


def test_registered_replay_ids_make_envs():
    for scene, env_id in REPLAY_ENV_IDS.items():
        assert env_id in gym.registry
    env = gym.make("CrowdNav-Hotel-v0")
    obs, _ = env.reset(seed=1000)
    assert env.observation_space.contains(obs)
    assert env.unwrapped.config.scenario == "replay" and env.unwrapped.config.humans.max_humans == 18
    obs, reward, terminated, truncated, info = env.step(np.zeros(2, np.float32))
    assert env.observation_space.contains(obs) and isinstance(reward, float)
    longer = gym.make("CrowdNav-Hotel-v0", extend_tracks=2.0).unwrapped.config
    assert longer.replay.extend_tracks == 2.0 and longer.humans.max_humans == 24  # people walk in: more at once


def test_a_replay_state_resumes_exactly(street):
    cfg = street_config(street)
    a, b = BatchCrowdSim(cfg, 2), BatchCrowdSim(cfg, 2)
    a.reset(seeds=[1000, 1001])
    for _ in range(5):
        a.step(np.ones((2, 2)) * 0.3)
    b.load_state_dict(a.state_dict())
    for _ in range(5):
        np.testing.assert_equal(a.step(np.full((2, 2), -0.2)), b.step(np.full((2, 2), -0.2)))


def test_humans_ignore_the_robot(street):
    """The same case with a robot that stands still and one that walks into the crowd: the same
    human trajectories."""
    cfg = street_config(street)
    still, walking = BatchCrowdSim(cfg, 1), BatchCrowdSim(cfg, 1)
    still.reset(seeds=[1004])
    walking.reset(seeds=[1004])
    for _ in range(20):
        still.step(np.zeros((1, 2)))
        walking.step(-walking.state.robot_pos.copy())  # toward the crowd's centre
        np.testing.assert_array_equal(still.state.human_pos, walking.state.human_pos)


def test_missing_data_is_one_clear_line(tmp_path):
    with pytest.raises(FileNotFoundError, match="CROWDNAV_ETHUCY_DIR"):
        resolve_source(ReplayConfig(source="eth", data_dir=str(tmp_path)))
    with pytest.raises(ValueError, match="replay.source"):
        load_sim_config({"scenario": "replay"})


# -- evaluation --------------------------------------------------------------------------------


REQUIRED = ("method", "experiment", "episodes", "first_case", "success_rate", "collision_rate", "timeout_rate",
            "nav_time_s", "path_length_m", "discomfort_time_fraction", "discounted_return", "sim_config", "records")


def test_evaluate_cli_on_any_4_column_file(street, tmp_path, capsys):
    out = tmp_path / "sf.json"
    assert main(["evaluate", "--method", "sf", "--real-crowd", str(street), "--frame-step", "0.4", "--scale", "1",
                 "--episodes", "3", "--first-case", "2", "--num-envs", "2", "--out", str(out), "--quiet"]) == 0
    data = json.loads(out.read_text())
    for key in REQUIRED:
        assert key in data
    assert data["experiment"] == "real-street" and data["method"] == "sf"
    assert data["sim_config"]["scenario"] == "replay" and data["sim_config"]["replay"]["source"] == str(street)
    assert [r["case"] for r in data["records"]] == [2, 3, 4]
    assert math.isclose(data["success_rate"] + data["collision_rate"] + data["timeout_rate"], 1.0)
    # The same episodes as run_episodes on the same cases.
    cfg = street_config(street)
    again = run_episodes(make_baseline("sf", cfg), cfg, [1002, 1003, 1004], num_envs=3)
    assert [r["outcome"] for r in again] == [r["outcome"] for r in data["records"]]
    assert [r["time"] for r in again] == [r["time"] for r in data["records"]]


def test_evaluate_cli_on_a_scene_with_orca(tmp_path, capsys):
    out = tmp_path / "orca.json"
    assert main(["evaluate", "--method", "orca", "--real-crowd", "zara2", "--episodes", "2", "--out", str(out),
                 "--quiet"]) == 0
    data = json.loads(out.read_text())
    assert data["experiment"] == "real-zara2" and data["robot_experiment"] == "fov360"
    assert data["sim_config"]["humans"]["num_humans"] == 20
    assert [r["seed"] for r in data["records"]] == [1000, 1001]


def test_evaluate_cli_names_the_robots_experiment_and_the_models_training_scenes(street, tmp_path, capsys):
    from crowdnav_dsrnn.paths import config_dir, experiment_stem, models_dir

    # A name with a dot keeps it (was "fov360_robot_v1" for fov360_robot_v1.5).
    assert experiment_stem("fov360_robot_v1.5") == "fov360_robot_v1.5"
    assert experiment_stem("config/experiments/fov360_robot_v1.5.yaml") == "fov360_robot_v1.5"
    assert experiment_stem("fov360") == "fov360"
    out = tmp_path / "mix.json"
    experiment = config_dir() / "experiments" / "fov360_robot_v1.5.yaml"
    assert main(["evaluate", "--model", str(models_dir() / "dsrnn_real_mix_fast_anneal_lr1e-4.pt"), "--experiment",
                 str(experiment), "--real-crowd", str(street), "--frame-step", "0.4", "--scale", "1",
                 "--episodes", "2", "--num-envs", "2", "--out", str(out), "--quiet"]) == 0
    data = json.loads(out.read_text())
    assert data["robot_experiment"] == "fov360_robot_v1.5" and data["sim_config"]["robot"]["v_pref"] == 1.5
    # As `crowdnav real-crowds` records it, so the report tells seen scenes from held-out ones.
    assert data["trained_among"] == ["eth", "univ", "zara1"]
    orca = tmp_path / "orca.json"
    assert main(["evaluate", "--method", "orca", "--experiment", "fov360_robot_v1.5", "--real-crowd", str(street),
                 "--frame-step", "0.4", "--scale", "1", "--episodes", "1", "--out", str(orca), "--quiet"]) == 0
    data = json.loads(orca.read_text())
    assert data["robot_experiment"] == "fov360_robot_v1.5" and "trained_among" not in data


def test_evaluate_cli_names_a_missing_recording(tmp_path, capsys):
    code = main(["evaluate", "--method", "orca", "--real-crowd", str(tmp_path / "none.txt"), "--episodes", "1"])
    assert code == 2
    err = capsys.readouterr().err
    assert "none.txt" in err and len(err.strip().splitlines()) == 1
    assert main(["evaluate", "--method", "orca", "--scale", "2", "--episodes", "1"]) == 2
    assert "--real-crowd" in capsys.readouterr().err
    assert main(["evaluate", "--method", "orca", "--extend-tracks", "2", "--episodes", "1"]) == 2
    assert "--real-crowd" in capsys.readouterr().err
    assert main(["evaluate", "--method", "orca", "--real-crowd", str(tmp_path / "none.txt"), "--extend-tracks", "-1",
                 "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert "extend_tracks must be >= 0" in err and len(err.strip().splitlines()) == 1


# -- every shipped method among the recorded crowds (crowdnav real-crowds) ---------------------------


def test_real_crowds_writes_one_summary_per_scene_and_method_and_skips_up_to_date_ones(street, tmp_path,
                                                                                         monkeypatch, capsys):
    from crowdnav_dsrnn.eval.real_crowds import real_crowds_markdown
    from crowdnav_dsrnn.sim.recordings import DATA_DIR_ENV

    data = tmp_path / "data"
    data.mkdir()
    (data / SCENES["hotel"]).write_text(street.read_text())
    monkeypatch.setenv(DATA_DIR_ENV, str(data))
    results = tmp_path / "results"
    args = ["real-crowds", "--scenes", "hotel", "--methods", "orca,dsrnn_fov360", "--episodes", "3",
            "--results", str(results), "--quiet"]
    assert main(args) == 0
    orca = json.loads((results / "real" / "hotel" / "orca.json").read_text())
    dsrnn = json.loads((results / "real" / "hotel" / "dsrnn_fov360.json").read_text())
    for summary in (orca, dsrnn):
        for key in REQUIRED:
            assert key in summary
        assert summary["experiment"] == "real-hotel" and summary["episodes"] == 3
        assert summary["sim_config"]["scenario"] == "replay"
        assert [r["seed"] for r in summary["records"]] == [1000, 1001, 1002]
    assert orca["robot_experiment"] == "fov360" and "model_global_step" not in orca
    assert dsrnn["model"] == "models/dsrnn_fov360.pt" and dsrnn["model_global_step"] > 0
    # The same episodes as `crowdnav evaluate --method orca --real-crowd hotel`.
    single = tmp_path / "single.json"
    assert main(["evaluate", "--method", "orca", "--real-crowd", "hotel", "--episodes", "3", "--out", str(single),
                 "--quiet"]) == 0
    assert json.loads(single.read_text())["records"] == orca["records"]
    capsys.readouterr()
    assert main(args) == 0  # up to date: nothing evaluated again
    assert "wrote 0 files" in capsys.readouterr().out
    table = real_crowds_markdown(results)
    row = next(line for line in table.splitlines() if line.startswith("| ORCA |"))
    assert f"{orca['success_rate']:.2f} / {orca['collision_rate']:.2f} / {orca['timeout_rate']:.2f}" in row
    assert any(line.startswith("| DS-RNN (fov360) |") for line in table.splitlines())
    assert real_crowds_markdown(tmp_path / "empty") == ""


def test_real_crowds_with_extended_tracks_is_its_own_evaluation(street, tmp_path, monkeypatch, capsys):
    from crowdnav_dsrnn.sim.recordings import DATA_DIR_ENV

    data = tmp_path / "data"
    data.mkdir()
    (data / SCENES["hotel"]).write_text(street.read_text())
    monkeypatch.setenv(DATA_DIR_ENV, str(data))
    args = ["real-crowds", "--scenes", "hotel", "--methods", "orca", "--episodes", "2", "--results",
            str(tmp_path / "results"), "--quiet"]
    out = tmp_path / "results" / "real" / "hotel" / "orca.json"
    assert main(args) == 0
    assert json.loads(out.read_text())["sim_config"]["replay"]["extend_tracks"] == 0.0
    capsys.readouterr()
    assert main(args + ["--extend-tracks", "1.2"]) == 0  # another setting: evaluated again
    assert "wrote 1 files" in capsys.readouterr().out
    summary = json.loads(out.read_text())
    assert summary["sim_config"]["replay"]["extend_tracks"] == 1.2 and summary["sim_config"]["humans"]["num_humans"] == 4
    assert main(args + ["--extend-tracks", "1.2"]) == 0
    assert "wrote 0 files" in capsys.readouterr().out
    # Beside the annotated results in the report.
    from crowdnav_dsrnn.eval.real_crowds import real_crowds_markdown

    results = tmp_path / "results"
    assert main(args + ["--extend-tracks", "1.2", "--results", str(results / "levers" / "extend_tracks_1.2s")]) == 0
    assert main(args + ["--force"]) == 0  # the annotated tracks again in results/real
    plain = json.loads(out.read_text())
    table = real_crowds_markdown(results)
    assert "tracks extended by 1.2 s" in table
    row = next(line for line in table.splitlines() if line.startswith("| ORCA |") and "->" in line)
    assert (f"{plain['success_rate']:.2f} / {plain['collision_rate']:.2f} -> "
            f"{summary['success_rate']:.2f} / {summary['collision_rate']:.2f}") in row


def test_speed_headroom_table_sets_each_faster_robot_beside_the_papers(street, tmp_path, monkeypatch, capsys):
    from crowdnav_dsrnn.eval.real_crowds import real_crowds_markdown
    from crowdnav_dsrnn.paths import config_dir
    from crowdnav_dsrnn.sim.recordings import DATA_DIR_ENV

    data = tmp_path / "data"
    data.mkdir()
    (data / SCENES["hotel"]).write_text(street.read_text())
    monkeypatch.setenv(DATA_DIR_ENV, str(data))
    results = tmp_path / "results"
    assert main(["real-crowds", "--scenes", "hotel", "--methods", "orca", "--episodes", "3", "--results",
                 str(results), "--quiet"]) == 0
    fast = results / "levers" / "robot_v1.5" / "real" / "hotel" / "orca.json"
    assert main(["evaluate", "--method", "orca", "--experiment", str(config_dir() / "experiments" / "fov360_robot_v1.5.yaml"),
                 "--real-crowd", "hotel", "--episodes", "3", "--out", str(fast), "--quiet"]) == 0
    paper = json.loads((results / "real" / "hotel" / "orca.json").read_text())
    faster = json.loads(fast.read_text())
    table = real_crowds_markdown(results)
    assert "### Speed headroom" in table
    rows = [line for line in table.splitlines() if re.match(r"\| ORCA \| \d\.\d \|", line)]
    assert [row.split(" | ")[1] for row in rows] == ["1.0", "1.5"]
    for row, r in zip(rows, (paper, faster)):
        cell = f"{r['success_rate']:.3f} / {r['collision_rate']:.3f} / {r['timeout_rate']:.3f}"
        assert cell in row
        # Only hotel is measured here, and no model was trained among any scene: all are held out.
        met = r["success_rate"] >= 0.90 and r["collision_rate"] <= 0.05
        assert row.endswith("| yes |" if met else "| no (hotel) |")
    fast.unlink()
    assert "### Speed headroom" not in real_crowds_markdown(results)


def test_walking_speeds_of_the_simulated_and_the_recorded_crowds(tmp_path, monkeypatch, capsys):
    from crowdnav_dsrnn.eval.real_crowds import real_crowds_markdown
    from crowdnav_dsrnn.sim.recordings import DATA_DIR_ENV

    results = tmp_path / "results"
    monkeypatch.setenv(DATA_DIR_ENV, str(tmp_path / "nowhere"))
    assert main(["real-crowds", "--walking-speeds", "--results", str(results)]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    data = tmp_path / "data"
    data.mkdir()
    # 39 steps at 0.9 m/s, 19 at 1.2, 9 at 1.7, and one person standing.
    people = write_recording(tmp_path / "people.txt", {
        1: walker(0, 40, (-6.0, 0.0), (0.9, 0.0)), 2: walker(0, 20, (6.0, 1.0), (-1.2, 0.0)),
        3: walker(0, 10, (0.0, -5.0), (0.0, 1.7)), 4: walker(0, 10, (2.0, 2.0), (0.0, 0.0))})
    for name in SCENES.values():
        (data / name).write_text(people.read_text())
    monkeypatch.setenv(DATA_DIR_ENV, str(data))
    assert main(["real-crowds", "--walking-speeds", "--results", str(results)]) == 0
    crowds = json.loads((results / "real" / "walking_speeds.json").read_text())["crowds"]
    recorded = crowds["hotel"]
    assert recorded["samples"] == 67
    assert recorded["above_1.0"] == pytest.approx(28 / 67, abs=1e-3)
    assert recorded["above_1.5"] == pytest.approx(9 / 67, abs=1e-3)
    assert recorded["percentiles"]["50"] == pytest.approx(0.9)
    # The reference's ORCA humans walk at about 1 m/s; the fast crowd at its own drawn speeds.
    unit, fast = crowds["ORCA, fov360"], crowds["ORCA, fov360_fast_humans"]
    assert unit["percentiles"]["90"] <= 1.0 + 1e-6 and unit["above_1.5"] == 0.0
    assert fast["percentiles"]["50"] > unit["percentiles"]["50"] + 0.15 and fast["above_1.5"] > 0.1
    (results / "real" / "hotel").mkdir()
    (results / "real" / "hotel" / "orca.json").write_text(json.dumps({
        "method": "orca", "episodes": 1, "success_rate": 1.0, "collision_rate": 0.0, "timeout_rate": 0.0,
        "nav_time_s": 10.0}))
    table = real_crowds_markdown(results).splitlines()
    assert any(line.startswith("| ORCA, fov360_fast_humans | 1.") for line in table)
    assert any(line.startswith("| zara2 | 0.90 |") for line in table)


def test_real_crowds_names_unknown_scenes_and_methods(capsys):
    assert main(["real-crowds", "--scenes", "atlantis"]) == 2
    err = capsys.readouterr().err
    assert "unknown --scenes ['atlantis']" in err and len(err.strip().splitlines()) == 1
    assert main(["real-crowds", "--methods", "orca,teleport"]) == 2
    assert "['teleport'] not available" in capsys.readouterr().err


# -- training among recorded crowds: mixed batches -------------------------------------------


TINY_NET = NetworkConfig(edge_rnn_size=8, node_rnn_size=8, output_size=8, head_hidden_size=8,
                         edge_input_embedding_size=8, edge_embedding_size=8, attention_size=8, robot_embedding_size=8)
"""A DS-RNN small enough for a few training updates in a test."""


def test_extra_slots_stay_empty_and_leave_the_episode_unchanged():
    from crowdnav_dsrnn.sim.env import CrowdSimVectorEnv, padded

    for experiment in ("fov90", "group10"):
        config = load_sim_config(experiment)
        n = config.humans.max_humans
        plain, wide = CrowdSimVectorEnv(config, 3), CrowdSimVectorEnv(padded(config, n + 7), 3)
        assert wide.config.humans.max_humans == n + 7 and padded(config, n) is config
        a, _ = plain.reset(seed=1000)
        b, _ = wide.reset(seed=1000)
        rng = np.random.default_rng(0)
        for _ in range(60):
            action = rng.uniform(-1.0, 1.0, (3, 2))
            a, ra, *_ = plain.step(action)
            b, rb, *_ = wide.step(action)
            np.testing.assert_array_equal(ra, rb)
            for key in ("spatial_edges", "spatial_mask", "visible", "human_velocities"):
                np.testing.assert_allclose(b[key][:, :n], a[key], err_msg=key)
            assert not b["spatial_mask"][:, n:].any() and not b["visible"][:, n:].any()
            np.testing.assert_allclose(b["spatial_edges"][:, n:],
                                       np.broadcast_to(b["spatial_edges"][:, n:n + 1], (3, 7, 2)))


def test_a_mixed_batch_is_its_parts_side_by_side(street):
    from crowdnav_dsrnn.sim.env import CrowdSimVectorEnv, MixedCrowdVectorEnv, padded

    recorded = street_config(street)
    slots = max(FOV360.humans.max_humans, recorded.humans.max_humans)
    mixed = MixedCrowdVectorEnv([(FOV360, 2), (recorded, 3)])
    alone = [CrowdSimVectorEnv(padded(FOV360, slots), 2), CrowdSimVectorEnv(padded(recorded, slots), 3)]
    obs, _ = mixed.reset(seed=1000)
    alone[0].reset(seed=[1000, 1001])
    alone[1].reset(seed=[1002, 1003, 1004])
    assert mixed.num_envs == 5 and obs["spatial_edges"].shape == (5, slots, 2)
    assert mixed.observation_space.contains(obs)
    finished = 0
    for _ in range(FOV360.max_steps + 1):  # at least every first episode ends
        action = np.tile([[0.0, 0.8]], (5, 1))
        obs, reward, terminated, truncated, info = mixed.step(action)
        parts = [alone[0].step(action[:2]), alone[1].step(action[2:])]
        for key in obs:
            np.testing.assert_array_equal(obs[key], np.concatenate([p[0][key] for p in parts]), err_msg=key)
        np.testing.assert_array_equal(reward, np.concatenate([p[1] for p in parts]))
        done = terminated | truncated
        if done.any():
            finished += int(done.sum())
            np.testing.assert_array_equal(info["_final_obs"], done)
            for i in np.flatnonzero(done):
                part, j = (parts[0], i) if i < 2 else (parts[1], i - 2)
                assert info["episode_return"][i] == part[4]["episode_return"][j]
                np.testing.assert_array_equal(info["final_obs"]["spatial_edges"][i],
                                              part[4]["final_obs"]["spatial_edges"][j])
            assert not info["episode_return"][~done].any()
    assert finished > 0


def test_a_mixed_batch_resumes_exactly_and_keeps_case_seeds_not_frames(street):
    from crowdnav_dsrnn.sim.env import MixedCrowdVectorEnv

    parts = [(FOV360, 2), (street_config(street), 2)]
    a, b = MixedCrowdVectorEnv(parts), MixedCrowdVectorEnv(parts)
    a.reset(seed=2000)
    rng = np.random.default_rng(3)
    for _ in range(30):
        a.step(rng.uniform(-1.0, 1.0, (4, 2)))
    saved = a.state_dict()
    assert set(saved["part1"]["frames"]) == {"case_seed"} and "frames" not in saved["part0"]
    b.load_state_dict(saved)
    for _ in range(60):
        action = rng.uniform(-1.0, 1.0, (4, 2))
        ra, rb = a.step(action), b.step(action)
        for key in ra[0]:
            np.testing.assert_array_equal(ra[0][key], rb[0][key])
        np.testing.assert_array_equal(ra[1], rb[1])
    with pytest.raises(ValueError, match="parts"):
        MixedCrowdVectorEnv(parts[:1]).load_state_dict(saved)


def test_a_replay_state_saved_with_every_frame_still_loads(street):
    cfg = street_config(street)
    a, b = BatchCrowdSim(cfg, 2), BatchCrowdSim(cfg, 2)
    a.reset(seeds=[1000, 1001])
    a.step(np.full((2, 2), 0.3))
    saved = a.state_dict()
    f = a.frames
    saved["frames"] = {"position": f.position, "present": f.present, "velocity": f.velocity,
                       "window_start": f.window_start}  # the format before case seeds were kept
    b.load_state_dict(saved)
    np.testing.assert_equal(a.step(np.full((2, 2), -0.2)), b.step(np.full((2, 2), -0.2)))


def test_mixed_batch_parts_must_share_the_robot(street):
    import dataclasses

    from crowdnav_dsrnn.sim.env import MixedCrowdVectorEnv

    other = dataclasses.replace(FOV360, robot=dataclasses.replace(FOV360.robot, fov_deg=90.0))
    with pytest.raises(ValueError, match="robot"):
        MixedCrowdVectorEnv([(FOV360, 2), (other, 2)])
    with pytest.raises(ValueError, match="at least one part"):
        MixedCrowdVectorEnv([(FOV360, 0)])


def test_training_among_a_recorded_crowd_validates_on_both_and_resumes(street, tmp_path, monkeypatch):
    import dataclasses

    from crowdnav_dsrnn.rl.ppo import TrainConfig, crowd_parts, make_env, sim_config_of, train

    cfg = TrainConfig(network=TINY_NET, num_envs=4, num_steps=8, total_steps=3 * 32, validate_every=3,
                      val_episodes=2, val_num_envs=2, checkpoint_every=1, torch_threads=1,
                      replay_scenes=(str(street),), replay_num_envs=2, run_dir=str(tmp_path / "full"))
    crowds = crowd_parts(cfg, sim_config_of(cfg))
    assert [c.scenario for c in crowds] == ["fov", "replay"] and crowds[1].replay.source == str(street)
    assert crowds[1].robot == crowds[0].robot
    vec = make_env(cfg, sim_config_of(cfg))
    assert [p.num_envs for p in vec.parts] == [2, 2] and vec.parts[1].config.scenario == "replay"
    full = train(cfg, progress=False)
    part = train(dataclasses.replace(cfg, total_steps=2 * 32, run_dir=str(tmp_path / "part")), progress=False)
    train(dataclasses.replace(cfg, run_dir=str(tmp_path / "part")), resume=part, progress=False)
    rows = []
    for run in (full, part):
        with open(run / "progress.csv", newline="") as fh:
            rows.append(list(csv.DictReader(fh)))
    assert [int(r["update"]) for r in rows[1]] == [1, 2, 3]
    for key in ("episodes", "value_loss", "val_success_rate"):
        assert [r[key] for r in rows[0]] == [r[key] for r in rows[1]], key
    last = rows[0][-1]
    assert float(last["val_success_rate"]) + float(last["val_collision_rate"]) + \
        float(last["val_timeout_rate"]) == pytest.approx(1.0)

    # crowdnav export --revalidate picks among the run's checkpoints in the crowds it trained among.
    import crowdnav_dsrnn.rl.rollout as rollout
    from crowdnav_dsrnn.eval.shipping import revalidate, revalidation_candidates

    played, real_run_episodes = [], rollout.run_episodes

    def spy(policy, config, seeds, **kwargs):
        played.append((config.scenario, list(seeds)))
        return real_run_episodes(policy, config, seeds, **kwargs)

    monkeypatch.setattr(rollout, "run_episodes", spy)
    ranked = revalidate(revalidation_candidates(full, "best")[:1], episodes=2, num_envs=2, progress=False)
    assert played == [("fov", [100, 101]), ("replay", [100, 101])]
    assert set(ranked[0]["revalidation"]) >= {"success_rate", "collision_rate"}
    # Per crowd too, so runs whose simulated crowds differ compare on the scenes they share.
    by_crowd = ranked[0]["revalidation_by_crowd"]
    assert list(by_crowd) == ["simulated", str(street)]
    pooled = (by_crowd["simulated"]["success_rate"] + by_crowd[str(street)]["success_rate"]) / 2
    assert ranked[0]["revalidation"]["success_rate"] == pytest.approx(pooled)


def test_replay_training_settings_are_checked():
    from crowdnav_dsrnn.rl.ppo import TrainConfig

    with pytest.raises(ValueError, match="go together"):
        TrainConfig(replay_scenes=("eth",))
    with pytest.raises(ValueError, match="multiple"):
        TrainConfig(num_envs=12, replay_scenes=("eth", "univ"), replay_num_envs=3)
    with pytest.raises(ValueError, match="below num_envs"):
        TrainConfig(num_envs=12, replay_scenes=("eth",), replay_num_envs=12)


def test_a_model_trained_among_a_scene_is_marked_seen_there_and_listed_as_a_real_crowd_model(
        street, tmp_path, monkeypatch):
    import shutil

    from crowdnav_dsrnn.eval.real_crowds import evaluate_real_crowds, real_crowds_markdown, real_methods
    from crowdnav_dsrnn.eval.shipping import read_shipped_model
    from crowdnav_dsrnn.eval.tables import models_markdown
    from crowdnav_dsrnn.rl.checkpoint import export_model
    from crowdnav_dsrnn.rl.ppo import TrainConfig, train
    from crowdnav_dsrnn.sim.recordings import DATA_DIR_ENV

    data = tmp_path / "data"
    data.mkdir()
    for scene in ("hotel", "zara2"):  # two "scenes" of the synthetic street
        shutil.copyfile(street, data / SCENES[scene])
    monkeypatch.setenv(DATA_DIR_ENV, str(data))
    run = train(TrainConfig(network=TINY_NET, num_envs=2, num_steps=8, total_steps=16, validate_every=0,
                            torch_threads=1, replay_scenes=("hotel",), replay_num_envs=1,
                            run_dir=str(tmp_path / "run")), progress=False)
    models = tmp_path / "models"
    models.mkdir()
    export_model(run / "checkpoints" / "last.pt", models / "dsrnn_real_mix.pt")
    assert ("dsrnn_real_mix", str(models / "dsrnn_real_mix.pt")) in real_methods(models)
    shipped = read_shipped_model(models / "dsrnn_real_mix.pt")
    assert shipped.training_scenes == ("hotel",) and "1 of them among the recorded crowds of hotel" in shipped.training
    assert "[real crowds table]" in models_markdown([shipped], {})

    results = tmp_path / "results"
    evaluate_real_crowds(["hotel", "zara2"], [("dsrnn_real_mix", str(models / "dsrnn_real_mix.pt"))], results,
                         episodes=2, progress=False)
    assert json.loads((results / "real" / "hotel" / "dsrnn_real_mix.json").read_text())["trained_among"] == ["hotel"]
    row = next(line for line in real_crowds_markdown(results).splitlines() if line.startswith("| DS-RNN (real_mix)"))
    hotel, zara2 = row.split("|")[2:4]
    assert hotel.strip().endswith("*seen*") and "seen" not in zara2
    # The held-out scenes against the goal, beside the ORCA-only model of the same robot.
    table = real_crowds_markdown(results)
    assert "### DS-RNN (real_mix) on the scenes it never saw" in table
    held_out = [line for line in table.splitlines() if line.startswith("| zara2 |") or line.startswith("| hotel |")]
    assert len(held_out) == 1 and held_out[0].startswith("| zara2 |") and "not yet" in held_out[0]
    mine = json.loads((results / "real" / "zara2" / "dsrnn_real_mix.json").read_text())
    orca_only = dict(mine, success_rate=0.5, collision_rate=0.5, method="dsrnn_fov360")
    orca_only.pop("trained_among")
    (results / "real" / "zara2" / "dsrnn_fov360.json").write_text(json.dumps(orca_only))
    row = next(line for line in real_crowds_markdown(results).splitlines() if line.startswith("| zara2 |"))
    met = mine["success_rate"] >= 0.90 and mine["collision_rate"] <= 0.05
    assert "0.500 / 0.500" in row and row.endswith("| yes |" if met else "| no |")
    # An ORCA-only model beside it that meets the goal is named in the verdict.
    (results / "real" / "zara2" / "dsrnn_fov360.json").write_text(json.dumps(dict(orca_only, success_rate=0.96,
                                                                                   collision_rate=0.04)))
    row = next(line for line in real_crowds_markdown(results).splitlines() if line.startswith("| zara2 |"))
    assert row.endswith(("| yes; DS-RNN (fov360): yes |" if met else "| no; DS-RNN (fov360): yes |"))


def test_a_crowd_variant_compares_with_the_models_of_the_experiment_it_varies():
    """A real-crowd model whose simulated crowd is a variant (fov360_fast_humans) is set beside the
    ORCA-only DS-RNN models of the experiment it varies (the same FoV 360 robot)."""
    from crowdnav_dsrnn.eval.real_crowds import _orca_only_models

    results = {("hotel", "dsrnn_fov360"): {}, ("hotel", "dsrnn_fov360_anneal"): {}, ("hotel", "dsrnn_fov90"): {},
               ("hotel", "dsrnn_real_mix"): {"trained_among": ["eth"]}, ("hotel", "orca"): {}}
    assert _orca_only_models(results, "fov360_fast_humans") == ["dsrnn_fov360", "dsrnn_fov360_anneal"]
    assert _orca_only_models(results, "fov360") == ["dsrnn_fov360", "dsrnn_fov360_anneal"]
    assert _orca_only_models(results, "group10_20") == []


def test_a_newcomer_in_a_freed_slot_starts_with_no_memory(street):
    """Issue 34, part 3: a recorded person who takes a freed human slot must not inherit the last
    occupant's memory. The batched runner needs no call of forget_slots for it: a slot stays empty
    for a step between two occupants (recordings.assign_slots), and an empty slot's spatial state
    is held at zero (spatial_mask 0), so at the newcomer's first step the slot's state is zero,
    as after the policy node's forget_slots."""
    import torch

    from crowdnav_dsrnn.rl.networks import build_network
    from crowdnav_dsrnn.rl.rollout import TorchPolicyAdapter

    cfg = street_config(street)
    rec = read_recording(street)
    slot = int(dict(zip(rec.ped_id.astype(int), rec.slot))[4])  # person 4 takes person 1's slot
    torch.manual_seed(0)
    agent = TorchPolicyAdapter(build_network(NetworkConfig()))
    sim = BatchCrowdSim(cfg, 1)
    obs = sim.reset(seeds=[1007])
    assert sim.frames.window_start[0] < 2.0  # this case's window sees person 1 leave and person 4 come
    agent.reset(1)
    done = np.ones(1, bool)
    before = sim.state.human_present[0].copy()
    newcomer_steps = 0
    for _ in range(40):
        agent.act(obs, done)
        done = np.zeros(1, bool)
        obs, *_ = sim.step(np.zeros((1, 2)))
        now = sim.state.human_present[0].copy()
        if now[slot] and not before[slot]:  # person 4's first step: the slot's state going in
            newcomer_steps += 1
            assert torch.count_nonzero(agent.hidden["spatial"][0, slot]) == 0
        elif now[slot]:
            assert torch.count_nonzero(agent.hidden["spatial"][0, slot]) > 0  # a memory while present
        before = now
    assert newcomer_steps == 1


def test_a_new_track_of_the_sensing_model_resets_its_slot():
    """An identity switch (or a new phantom) of the sensing model is a new track: the observation's
    slot_reset marks it (sensing_switched()), so DS-RNN starts that slot over, in the batched
    runner and in PPO's rollouts alike; with perfect sensing slot_reset stays 0."""
    import dataclasses

    from crowdnav_dsrnn.sim.config import SensingConfig

    switching = dataclasses.replace(FOV360, sensing=SensingConfig(id_switch_rate=2.0))
    for config, expect_any in ((switching, True), (FOV360, False)):
        sim = BatchCrowdSim(config, 4)
        obs = sim.reset(seeds=[1000, 1001, 1002, 1003])
        marked = 0
        for _ in range(20):
            obs, *_ = sim.step(np.zeros((4, 2)))
            np.testing.assert_array_equal(obs["slot_reset"] > 0.5, sim.sensing_switched())
            marked += int(obs["slot_reset"].sum())
        assert (marked > 0) == expect_any
