"""Turning what users pass as a scenario (preset name, file path, dict, Scenario) into a Scenario."""

from __future__ import annotations

from typing import Any

from ._core import Scenario


def as_scenario(scenario: Any) -> Scenario:
    """Coerce ``scenario`` into a validated :class:`Scenario`.

    Accepts a :class:`Scenario`, a preset name (see :func:`crash_env.presets`), a path to a
    ``.toml``/``.json``/``.yaml`` file, or a dict with the scenario's fields. Raises
    ``ScenarioError``/``EnvConfigError`` (both ``ValueError``) naming the offending field otherwise.
    """
    return Scenario.coerce_from(scenario)
