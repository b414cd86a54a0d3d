"""Typed configuration: YAML under `config/`, loaded into dataclasses, validated once."""

from usv_companion.config.loader import ConfigError, config_dir, load_section, load_yaml

__all__ = ["ConfigError", "config_dir", "load_section", "load_yaml"]
