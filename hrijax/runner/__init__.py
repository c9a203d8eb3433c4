"""Library side of the experiment runner: configs, the results store, the registry."""

from hrijax.runner.config import (
    ConfigError,
    apply_overrides,
    config_to_dict,
    load_config,
    parse_set,
)
from hrijax.runner.registry import EXPERIMENTS, load_experiment
from hrijax.runner.store import ResultStore, markdown_table, write_atomic

__all__ = [
    "EXPERIMENTS",
    "ConfigError",
    "ResultStore",
    "apply_overrides",
    "config_to_dict",
    "load_config",
    "load_experiment",
    "markdown_table",
    "parse_set",
    "write_atomic",
]
