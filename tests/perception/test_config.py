"""The perception config: TOML, defaults, and the trainer's TrainConfig."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from frtools.errors import ConfigError
from frtools.train.perception import (
    AugmentConfig,
    PerceptionConfig,
    from_train_config,
    perception_config,
)

PIPELINE = Path(__file__).resolve().parents[2] / "pipelines" / "perception.toml"


def test_pipeline_file_states_the_defaults() -> None:
    config = perception_config(dataset=Path("d"), out=Path("o"), toml_path=PIPELINE)
    assert config == PerceptionConfig(dataset=Path("d"), out=Path("o"))
    assert (config.lr, config.batch_size) == (1e-3, 128)
    assert config.augment == AugmentConfig()


def test_overrides_win_and_augmentations_switch_off(tmp_path: Path) -> None:
    toml = tmp_path / "p.toml"
    toml.write_text("[train]\nepochs = 3\n[augment]\nflip = false\nerase_area = [0.1, 0.2]\n")
    config = perception_config(dataset=Path("d"), out=Path("o"), toml_path=toml,
                               overrides={"epochs": 5, "seed": None, "device": "cpu"})
    assert config.epochs == 5
    assert config.seed == 0
    assert config.device == "cpu"
    assert not config.augment.flip
    assert config.augment.blur
    assert config.augment.erase_area == (0.1, 0.2)
    assert PerceptionConfig.from_dict(json.loads(config.to_json())) == config


def test_unknown_and_mistyped_fields_name_the_file(tmp_path: Path) -> None:
    toml = tmp_path / "bad.toml"
    toml.write_text("[augment]\nflipp = true\n")
    with pytest.raises(ConfigError, match=r"bad\.toml: unknown perception config field\(s\) "
                                          r"augment\.flipp"):
        perception_config(dataset=Path("d"), out=Path("o"), toml_path=toml)
    toml.write_text("[train]\nbatch_size = 'big'\n[perception]\n")
    with pytest.raises(ConfigError, match=r"bad\.toml: field 'batch_size' = 'big' is not a int"):
        perception_config(dataset=Path("d"), out=Path("o"), toml_path=toml)
    with pytest.raises(ConfigError, match=r"'augment\.flip_p' = 1\.5: must be in \[0, 1\]"):
        PerceptionConfig(augment=AugmentConfig(flip_p=1.5)).validate()


def test_from_the_trainers_config() -> None:
    from frtools.train.config import build_config

    train = build_config(dataset=Path("ds"), out=Path("m"), model="perception",
                         overrides={"epochs": 2, "device": "cpu", "seed": 7})
    config = from_train_config(train, toml_path=PIPELINE)
    assert (config.dataset, config.out, config.epochs, config.seed) == (Path("ds"), Path("m"), 2, 7)
    assert (config.lr, config.batch_size, config.device) == (1e-3, 128, "cpu")
    assert config.augment == AugmentConfig()
    assert config.lr_schedule == "constant"
    cosine = build_config(dataset=Path("ds"), out=Path("m"), model="perception",
                          overrides={"lr_schedule": "cosine"})
    assert from_train_config(cosine, toml_path=PIPELINE).lr_schedule == "cosine"
    with pytest.raises(ConfigError, match=r"perception config field 'lr_schedule' = 'step'"):
        PerceptionConfig(lr_schedule="step").validate()
