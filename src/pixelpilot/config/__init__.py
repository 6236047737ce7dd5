"""Run configuration: the typed schema (``schema``) and its loader (``loader``)."""

from pixelpilot.config.loader import (
    apply_overrides,
    code_modules,
    config_from_dict,
    config_to_yaml,
    load_config,
    parse_yaml,
    validate_section,
)
from pixelpilot.config.schema import (
    SECTIONS,
    AgentConfig,
    EncoderConfig,
    EnvConfig,
    EvalConfig,
    GuideConfig,
    NetworkConfig,
    ReplayConfig,
    RunConfig,
    ShieldConfig,
    TrainConfig,
    WrapperConfig,
    register_section,
)

__all__ = [
    "SECTIONS", "AgentConfig", "EncoderConfig", "EnvConfig", "EvalConfig", "GuideConfig", "NetworkConfig", "ReplayConfig",
    "RunConfig", "ShieldConfig", "TrainConfig", "WrapperConfig", "apply_overrides", "code_modules", "config_from_dict", "config_to_yaml",
    "load_config",
    "parse_yaml", "register_section", "validate_section",
]
