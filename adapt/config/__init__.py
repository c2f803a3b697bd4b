"""The configuration: ``schema`` (frozen dataclasses, one per section, a comment per field),
``load`` (YAML with ``_base_`` inheritance, ``a.b=c`` overrides, validation, output), ``moved``
(where each key of the flat layout went) and ``presets`` (the YAML files shipped in ``configs/``).

Layer 4. Only ``adapt.config``, ``adapt.commands``, ``adapt.inspect``, ``adapt.routes`` and
``adapt.cli`` import this package: the layers below take plain arguments (``adapt.commands.build`` maps a Config to
them). It may import ``adapt.utils``, ``adapt.errors`` and, for the names and rules it checks at
load, the registries of ``adapt.models.heads``, ``adapt.data.formats``,
``adapt.training.distill`` and ``adapt.training.monitor``.
"""

from adapt.config.load import MOVED, default_name, distill_settings, load_config, read_overrides, read_yaml, to_dict, to_yaml, unknown_name
from adapt.config.schema import (
    CacheConfig,
    Config,
    CropsConfig,
    DataConfig,
    DinoConfig,
    EvalConfig,
    HeadConfig,
    InfoNCEConfig,
    LowLightConfig,
    ModelConfig,
    OptimConfig,
    PretrainConfig,
    RuntimeConfig,
    TrainConfig,
    VideoConfig,
)

__all__ = [
    "CacheConfig",
    "Config",
    "CropsConfig",
    "DataConfig",
    "DinoConfig",
    "EvalConfig",
    "HeadConfig",
    "InfoNCEConfig",
    "LowLightConfig",
    "MOVED",
    "ModelConfig",
    "OptimConfig",
    "PretrainConfig",
    "RuntimeConfig",
    "TrainConfig",
    "VideoConfig",
    "default_name",
    "distill_settings",
    "load_config",
    "read_overrides",
    "read_yaml",
    "to_dict",
    "to_yaml",
    "unknown_name",
]
