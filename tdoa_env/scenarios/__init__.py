"""Scenario presets shipped as TOML (see ``tdoa_env.core.config.SCENARIO_PRESETS``)."""
