"""The one resolver (crowdnav_dsrnn.methods): what a method spec names, without building it."""

from __future__ import annotations

import pytest

from crowdnav_dsrnn.methods import method_source
from crowdnav_dsrnn.paths import ModelNotFoundError
from crowdnav_dsrnn.rl.checkpoint import save_checkpoint
from crowdnav_dsrnn.sim.config import load_sim_config, to_dict


def test_a_baseline_plays_fov360_from_config():
    source = method_source("orca")
    assert (source.spec, source.experiment, source.sim_config) == ("orca", "fov360", None)


def test_a_model_names_its_file_and_its_training_experiment(tmp_path, tiny_network, monkeypatch):
    sim_config = load_sim_config("fov90")
    trained = save_checkpoint(tmp_path / "m.pt", tiny_network(), sim_config, kind="model",
                              config={"experiment": "config/experiments/fov90.yaml"})
    anonymous = save_checkpoint(tmp_path / "n.pt", tiny_network(), sim_config, kind="model")
    monkeypatch.chdir(tmp_path)
    source = method_source("m.pt")  # relative to the working directory: the node gets it absolute
    assert source.spec == str(trained.resolve()) and source.experiment == "fov90"
    assert source.sim_config == to_dict(sim_config)
    assert method_source(anonymous).experiment == "model"
    with pytest.raises(ModelNotFoundError):
        method_source(tmp_path / "missing.pt")
