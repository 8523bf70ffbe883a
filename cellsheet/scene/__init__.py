"""Scenes: TOML files validated into attrs classes."""

from .loader import (apply_overrides, dotted_items, load_scene, parse_override, scene_from_dict,
                     scene_to_dict, scene_to_toml)
from .packaged import packaged_names, packaged_path, scene_file
from .params import describe_params, param
from .schema import (BoundaryConfig, DomainConfig, InitialConfig, OutputConfig, RuleConfig,
                     RunConfig, Scene)

__all__ = ["load_scene", "dotted_items", "scene_from_dict", "scene_to_dict", "scene_to_toml", "apply_overrides",
           "parse_override", "packaged_names", "packaged_path", "scene_file", "param", "describe_params", "Scene", "RunConfig", "InitialConfig",
           "DomainConfig", "BoundaryConfig", "OutputConfig", "RuleConfig"]
