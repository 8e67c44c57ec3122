import json

import pytest

from dtpolicy import ConfigError, DTConfig, LoraSettings, Normalization


def test_roundtrip_through_json(tmp_path):
    config = DTConfig(obs_dim=3, act_dim=2, lora=LoraSettings(r=4), target_return=-12.5, task="toy",
                      normalization=Normalization([1.0, 2, 3], [1.0, 1, 2], [0.0, 0], [1.0, 3], 7.0,
                                                  [-1.0, -2], [1.0, 2]))
    config.save(tmp_path)
    loaded = DTConfig.load(tmp_path)
    assert loaded == config
    assert isinstance(loaded.lora, LoraSettings) and isinstance(loaded.normalization, Normalization)
    assert json.loads((tmp_path / "config.json").read_text())["normalization"]["return_scale"] == 7.0


@pytest.mark.parametrize("kwargs, match", [
    (dict(obs_dim=0, act_dim=1), "obs_dim"),
    (dict(obs_dim=2, act_dim=1, n_embd=30, n_head=4), "divisible"),
    (dict(obs_dim=2, act_dim=1, dropout=1.5), "dropout"),
    (dict(obs_dim=2, act_dim=1, target_return=float("nan")), "target_return"),
    (dict(obs_dim=2, act_dim=1, normalization=Normalization([0.0], [1.0], [0.0], [1.0])), "obs_mean has length 1"),
    (dict(obs_dim=1, act_dim=1, normalization=Normalization([0.0], [0.0], [0.0], [1.0])), "obs_std must be > 0"),
    (dict(obs_dim=1, act_dim=1, normalization=Normalization([0.0], [1.0], [0.0], [1.0], action_low=[0.0])),
     "given together"),
])
def test_invalid_values_are_named(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        DTConfig(**kwargs)


def test_unknown_keys_and_bad_files(tmp_path):
    data = DTConfig(obs_dim=1, act_dim=1).to_dict()
    with pytest.raises(ConfigError, match="unknown keys \\['colour'\\]"):
        DTConfig.from_dict({**data, "colour": 1})
    with pytest.raises(ConfigError, match="config.lora: unknown keys"):
        DTConfig.from_dict({**data, "lora": {"rank": 3}})
    with pytest.raises(FileNotFoundError, match="not a dtpolicy model folder"):
        DTConfig.load(tmp_path)
    (tmp_path / "config.json").write_text("{not json")
    with pytest.raises(ConfigError, match="not valid JSON"):
        DTConfig.load(tmp_path)


def test_infinite_action_bounds_allowed_nan_rejected():
    Normalization([0.0], [1.0], [0.0], [1.0], action_low=[-float("inf")], action_high=[1.0]).validate(1, 1)
    with pytest.raises(ConfigError, match="non-NaN"):
        Normalization([0.0], [1.0], [0.0], [1.0], action_low=[float("nan")], action_high=[1.0]).validate(1, 1)
