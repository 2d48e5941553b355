"""The sensing model: identity, its statistics against its parameters, occlusion, and the fit."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from crowdnav_dsrnn.eval.perception_fit import RANGE_BINS, fit_sensing, measure_model
from crowdnav_dsrnn.sim.batch import BatchCrowdSim
from crowdnav_dsrnn.sim.config import SensingConfig, load_sensing_config, load_sim_config
from crowdnav_dsrnn.sim.sensing import (
    SensingState, occluded_fraction, pack_sensing, sense_batch, sensing_seed_state,
)


def test_perfect_sensing_is_the_identity():
    """The kernel run with the identity parameters gives exactly the fast path's observations."""
    cfg = load_sim_config("turtlebot")
    assert cfg.sensing.is_identity
    fast, kernel = BatchCrowdSim(cfg, 8), BatchCrowdSim(cfg, 8)
    kernel.noisy_sensing = True
    obs_a, obs_b = fast.reset(seeds=range(8)), kernel.reset(seeds=range(8))
    rng = np.random.default_rng(0)
    for _ in range(60):
        for key in obs_a:
            np.testing.assert_array_equal(obs_a[key], obs_b[key], err_msg=key)
        action = rng.uniform(-1, 1, (8, 2))
        obs_a, *_ = fast.step(action)
        obs_b, *_ = kernel.step(action)


def _scene(cfg: SensingConfig, num_envs: int, human=(3.0, 0.0), velocity=(0.0, 0.0), radius=0.3, slots=1,
           fov=math.radians(69.4), dt=0.25):
    """The kernel on ``num_envs`` copies of one static scene: robot at the origin facing +x."""
    params = pack_sensing(cfg, fov, 0.0, dt)
    state = SensingState.zeros(num_envs, slots)
    for i in range(num_envs):
        state.rng[i] = sensing_seed_state(i)
    h_pos = np.zeros((num_envs, slots, 2))
    h_pos[:, 0] = human
    h_vel = np.zeros((num_envs, slots, 2))
    h_vel[:, 0] = velocity
    present = np.zeros((num_envs, slots), bool)
    present[:, 0] = True
    outs = (np.zeros((num_envs, slots, 2)), np.zeros((num_envs, slots, 2)), np.zeros((num_envs, slots), bool),
            np.zeros((num_envs, slots), bool), np.zeros((num_envs, slots), bool))

    def step():
        sense_batch(*params, np.ones(num_envs, bool), state.rng, np.zeros((num_envs, 2)), np.zeros(num_envs),
                    h_pos, h_vel, np.full((num_envs, slots), radius), present, state.hits, state.misses,
                    state.confirmed, state.fp_left, state.fp_pos, *outs)
        return [o.copy() for o in outs]
    return step


INSIDE, OUTSIDE = np.array([[[3.0, 0.0]]]), np.array([[[-3.0, 0.0]]])
"""One person in view / behind the robot (at the origin, facing +x)."""


def _one_person(cfg: SensingConfig, published: bool):
    """The kernel on one person whose position each call gives; returns whether the track was
    published (``published``) or switched / ended (not ``published``) in that step."""
    params = pack_sensing(cfg, math.radians(69.4), 0.0, 0.25)
    state = SensingState.zeros(1, 1)
    outs = [np.zeros((1, 1, 2)), np.zeros((1, 1, 2)), np.zeros((1, 1), bool), np.zeros((1, 1), bool),
            np.zeros((1, 1), bool)]

    def step(h_pos):
        sense_batch(*params, np.ones(1, bool), state.rng, np.zeros((1, 2)), np.zeros(1), h_pos, np.zeros((1, 1, 2)),
                    np.full((1, 1), 0.3), np.ones((1, 1), bool), state.hits, state.misses, state.confirmed,
                    state.fp_left, state.fp_pos, *outs)
        return bool(outs[3 if published else 4][0, 0])
    return step


def test_detection_probability_noise_and_latency_match_their_parameters():
    n = 4000
    cfg = SensingConfig(range_bins=(2.0, 4.0), detection_prob=(1.0, 0.7, 0.2), position_noise=(0.0, 0.12, 0.5),
                        latency=0.3)
    step = _scene(cfg, n, human=(3.0, 0.0), velocity=(1.0, -0.5))
    pos, _, _, detected, _ = step()
    rate = detected[:, 0].mean()
    assert abs(rate - 0.7) < 4 * math.sqrt(0.7 * 0.3 / n)
    err = pos[detected[:, 0], 0] - np.array([3.0, 0.0])
    # Latency: the published position is where the human was 0.3 s ago; noise 0.12 m per axis.
    assert err.mean(axis=0) == pytest.approx([-0.3, 0.15], abs=4 * 0.12 / math.sqrt(len(err)))
    assert err.std(axis=0) == pytest.approx([0.12, 0.12], rel=0.06)


def test_confirmation_delay_track_loss_and_identity_switches():
    cfg = SensingConfig(confirm_delay=0.5, max_age=0.5)  # 2 steps to confirm, 2 steps of grace
    step = _scene(cfg, 1)
    published = [bool(step()[3][0, 0]) for _ in range(4)]
    assert published == [False, False, True, True]  # published at the third detection in a row

    switching = SensingConfig(id_switch_rate=0.4)
    step = _scene(switching, 3000)
    switches = np.mean([step()[4][:, 0].mean() for _ in range(10)])
    expected = 1.0 - math.exp(-0.4 * 0.25)
    assert abs(switches - expected) < 4 * math.sqrt(expected / 30000)


def test_track_loss_needs_a_new_confirmation():
    cfg = SensingConfig(confirm_delay=0.5, max_age=0.5)
    step = _one_person(cfg, published=True)
    seq = [step(INSIDE) for _ in range(3)] + [step(OUTSIDE) for _ in range(2)] + [step(INSIDE)]
    assert seq == [False, False, True, False, False, True]          # a 2-step gap: the track survives
    seq = [step(OUTSIDE) for _ in range(3)] + [step(INSIDE) for _ in range(3)]
    assert seq == [False, False, False, False, False, True]         # a 3-step gap: confirmed again


@pytest.mark.parametrize("forget", [False, True])
def test_a_lost_track_is_forgotten_only_with_forget_lost(forget):
    """A confirmed track missed for longer than max_age ends; with ``forget_lost`` its slot is
    flagged (the simulator clears its memory, as the policy node frees a deleted track's slot)."""
    cfg = SensingConfig(confirm_delay=0.5, max_age=0.5, forget_lost=forget)
    assert cfg.is_identity is False
    step = _one_person(cfg, published=False)
    ended = [step(INSIDE) for _ in range(3)] + [step(OUTSIDE) for _ in range(5)]
    assert ended == [False] * 5 + [forget] + [False] * 2  # flagged once, at the third missed step
    assert [step(OUTSIDE) for _ in range(3)] == [False] * 3  # an unconfirmed track has nothing to forget
    assert SensingConfig(forget_lost=True).is_identity is False and SensingConfig().is_identity


def test_forget_lost_clears_the_memory_of_a_person_out_of_view():
    """In the simulator, with forget_lost a person who left the view for longer than max_age is
    unknown again (mask 0, the dummy position); without it the paper's memory keeps them."""
    base = load_sim_config("turtlebot")
    masks = {}
    for forget in (False, True):
        cfg = dataclasses.replace(base, sensing=SensingConfig(max_age=0.5, forget_lost=forget))
        sim = BatchCrowdSim(cfg, 16)
        obs = sim.reset(seeds=range(16))
        seen = np.zeros((16, cfg.humans.num_humans), bool)
        for _ in range(40):
            obs, *_ = sim.step(np.tile([0.0, 1.0], (16, 1)))  # turning on the spot: people come and go
            seen |= obs["visible"] > 0.5
        masks[forget] = (obs["spatial_mask"] > 0.5, obs["visible"] > 0.5, seen)
    kept, _, seen = masks[False]
    assert np.array_equal(kept, seen)  # the paper's memory: everyone seen is still known
    known, visible, seen = masks[True]
    assert np.all(known <= seen) and np.all(visible <= known) and (known < seen).any()


def test_false_positives_appear_at_their_rate_in_free_slots_and_inside_the_view():
    n = 3000
    cfg = SensingConfig(false_positive_rate=0.8, false_positive_duration=0.5, max_range=6.0)
    step = _scene(cfg, n, slots=3)
    counts, positions = [], []
    for _ in range(12):
        pos, _, present, detected, switched = step()
        counts.append(switched[:, 1:].sum() / n)  # new phantoms (slot 0 holds the real human)
        positions.append(pos[:, 1:][detected[:, 1:]])
    expected = 1.0 - math.exp(-0.8 * 0.25)
    # One draw per step; with two free slots there is almost always one for a new phantom.
    assert np.mean(counts) == pytest.approx(expected, rel=0.06)
    p = np.concatenate(positions)
    assert np.all(np.abs(np.arctan2(p[:, 1], p[:, 0])) <= math.radians(69.4) / 2 + 1e-9)
    assert np.all(np.hypot(p[:, 0], p[:, 1]) <= 6.0 + 1e-9)


def test_occlusion_geometry_on_hand_built_scenes():
    def hidden(target, *others, radius=0.3):
        o = np.array(others, dtype=float).reshape(-1, 2)
        return occluded_fraction(0.0, 0.0, target[0], target[1], radius, o[:, 0].copy(), o[:, 1].copy(),
                                 np.full(len(o), 0.3), 9)

    assert hidden((4.0, 0.0), (2.0, 0.0)) == 1.0          # right behind a nearer person
    assert hidden((2.0, 0.0), (4.0, 0.0)) == 0.0          # a farther person hides nobody
    assert hidden((4.0, 1.0), (2.0, 0.0)) == 0.0          # beside it, seen from the camera
    partly = hidden((4.0, 0.5), (2.0, 0.0))               # two thirds of its width behind the person
    assert 0.5 < partly < 0.85
    left, right = hidden((4.0, 0.0), (3.0, 0.2)), hidden((4.0, 0.0), (3.0, -0.2))
    assert left < 1.0 and right < 1.0
    assert hidden((4.0, 0.0), (3.0, 0.2), (3.0, -0.2)) == 1.0  # two people together cover it all
    # In the kernel: the hidden person is not detected, the nearer one is.
    cfg = SensingConfig(occlusion=True)
    params = pack_sensing(cfg, math.radians(69.4), 0.0, 0.25)
    state = SensingState.zeros(1, 2)
    h_pos = np.array([[[4.0, 0.0], [2.0, 0.0]]])
    outs = [np.zeros((1, 2, 2)), np.zeros((1, 2, 2)), np.zeros((1, 2), bool), np.zeros((1, 2), bool),
            np.zeros((1, 2), bool)]
    sense_batch(*params, np.ones(1, bool), state.rng, np.zeros((1, 2)), np.zeros(1), h_pos, np.zeros((1, 2, 2)),
                np.full((1, 2), 0.3), np.ones((1, 2), bool), state.hits, state.misses, state.confirmed,
                state.fp_left, state.fp_pos, *outs)
    assert outs[3].tolist() == [[False, True]]


def test_fit_recovers_the_parameters_of_data_generated_by_the_model():
    base = load_sim_config("turtlebot")
    cfg = dataclasses.replace(base, humans=dataclasses.replace(base.humans, num_humans=6, num_humans_range=(3, 6)))
    true = SensingConfig(occlusion=True, range_bins=RANGE_BINS,
                         detection_prob=(0.9, 0.9, 0.85, 0.8, 0.7, 0.6, 0.5, 0.5),
                         position_noise=(0.05, 0.05, 0.08, 0.1, 0.15, 0.2, 0.25, 0.3), confirm_delay=0.5,
                         max_age=2.0, id_switch_rate=0.05, false_positive_rate=0.2, false_positive_duration=0.5,
                         latency=0.2)
    data = measure_model(dataclasses.replace(cfg, sensing=true), range(20_000, 20_200))
    fit, diagnostics = fit_sensing(data)
    well_sampled = [k for k, row in enumerate(diagnostics["statistics"]["bins"]) if row["continuation_n"] >= 200]
    assert len(well_sampled) >= 4
    for k in well_sampled:
        assert fit.detection_prob[k] == pytest.approx(true.detection_prob[k], abs=0.06)
        assert fit.position_noise[k] == pytest.approx(true.position_noise[k], rel=0.6)
    assert fit.confirm_delay == true.confirm_delay
    assert fit.latency == pytest.approx(true.latency, abs=0.03)
    assert fit.false_positive_duration == pytest.approx(true.false_positive_duration, abs=0.15)
    # A quarter of the episodes have no free slot for a phantom: the rate seen is 3/4 of the model's.
    assert fit.false_positive_rate == pytest.approx(0.75 * true.false_positive_rate, rel=0.35)
    # Swaps between crossing people add to the identity switches; the order of magnitude holds.
    assert true.id_switch_rate * 0.7 < fit.id_switch_rate < true.id_switch_rate * 2.5
    assert fit.occlusion


def test_sensing_presets_and_files(tmp_path):
    assert load_sensing_config("perfect").is_identity
    path = tmp_path / "s.yaml"
    path.write_text("sensing:\n  latency: 0.1\n  range_bins: [2.0]\n  detection_prob: [1.0, 0.5]\n")
    loaded = load_sensing_config(path)
    assert loaded.latency == 0.1 and loaded.detection_prob == (1.0, 0.5) and not loaded.is_identity
    path.write_text("sensing:\n  detection_prob: [0.5, 0.5]\n")
    with pytest.raises(ValueError, match="one per range bin"):
        load_sensing_config(path)
    with pytest.raises(FileNotFoundError, match="perfect, noisy or a YAML path"):
        load_sensing_config(tmp_path / "missing.yaml")


def test_start_probability_calibration_reproduces_the_published_rates():
    """Detections in runs: data made with start_prob below detection_prob. The fit takes
    detection_prob from the continuations, then calibrates start_prob by simulation until the
    model publishes as often as the data (start_prob itself is weakly identified: the published
    rate depends on it much less than on detection_prob)."""
    from crowdnav_dsrnn.eval.perception_fit import calibrate_start_prob, statistics

    cfg = load_sim_config("turtlebot")
    bins = (3.0, 6.0)
    true = SensingConfig(range_bins=bins, detection_prob=(0.9, 0.85, 0.6), start_prob=(0.5, 0.3, 0.2),
                         confirm_delay=0.5, max_age=2.0)
    seeds = range(30_000, 30_150)
    data = measure_model(dataclasses.replace(cfg, sensing=true), seeds)
    fit, _ = fit_sensing(data, bins=bins)
    assert fit.detection_prob[:2] == pytest.approx(true.detection_prob[:2], abs=0.05)
    before = statistics(measure_model(dataclasses.replace(cfg, sensing=fit), seeds), bins)["bins"]
    calibrated, history = calibrate_start_prob(fit, data, cfg, seeds, iterations=8, bins=bins)
    after = statistics(measure_model(dataclasses.replace(cfg, sensing=calibrated), seeds), bins)["bins"]
    target = statistics(data, bins)["bins"]
    assert len(history) == 8
    for k in (0, 1):
        assert calibrated.start_prob[k] < calibrated.detection_prob[k]
        assert calibrated.start_prob[k] == pytest.approx(true.start_prob[k], abs=0.15)
        # Independent steps (start = detection) publish too often; the calibrated model does not.
        assert before[k]["published_rate"] - target[k]["published_rate"] > 0.05
        assert after[k]["published_rate"] == pytest.approx(target[k]["published_rate"], abs=0.03)


def test_measurements_record_the_robot_yaw_rate_per_driver():
    """The fit's measurements carry the robot's yaw rate, so the published rate can be split by how
    fast the camera turns; a model can drive instead of ORCA, and old data (no yaw rates) loads."""
    from crowdnav_dsrnn.eval.perception_fit import TURN_BINS, Measurements, statistics

    cfg = load_sim_config("turtlebot")
    seeds = range(40_000, 40_004)
    orca = measure_model(cfg, seeds, max_steps=40)
    model = measure_model(cfg, seeds, max_steps=40, driver="dsrnn_turtlebot.pt")
    for data in (orca, model):
        assert data.yaw_rate is not None and len(data.yaw_rate) == len(data.range)
        assert np.all(np.abs(data.yaw_rate) <= cfg.robot.max_angular_speed + 1e-9)
        stats = statistics(data)
        assert len(stats["by_turn"]) == len(TURN_BINS) + 1
        view = data.in_view & (data.occluded <= 0.5)
        assert sum(row["in_view"] for row in stats["by_turn"]) == int(view.sum())
    # Different drivers give different episodes; the DS-RNN model turns.
    assert not np.array_equal(orca.yaw_rate, model.yaw_rate)
    assert statistics(model)["mean_abs_yaw_rate"] > 0.05
    again = Measurements.from_json(model.to_json())
    np.testing.assert_allclose(again.yaw_rate, model.yaw_rate, atol=1e-4)
    legacy = model.to_json()
    del legacy["yaw_rate"]
    old = Measurements.from_json(legacy)
    assert old.yaw_rate is None and statistics(old)["by_turn"] == []
