"""Turning what users pass as a scenario (preset name, file path, dict, Scenario) into a Scenario."""

from __future__ import annotations

import os
from typing import Any

from ._core import Scenario, presets


def as_scenario(scenario: Any) -> Scenario:
    """Coerce ``scenario`` into a validated :class:`Scenario`.

    Accepts a :class:`Scenario`, a preset name (see :func:`crash_env.presets`), a path to a
    ``.toml``/``.json``/``.yaml`` file, or a dict with the scenario's fields. Raises ``ValueError``
    naming the offending field otherwise.
    """
    if isinstance(scenario, Scenario):
        return scenario
    if isinstance(scenario, dict):
        return Scenario.from_dict(scenario)
    if isinstance(scenario, (str, os.PathLike)):
        s = os.fspath(scenario)
        if s in presets():
            return Scenario.preset(s)
        if os.path.splitext(s)[1].lower() in (".toml", ".json", ".yaml", ".yml"):
            return Scenario.from_file(s)
        return Scenario.preset(s)  # raises ValueError listing the presets
    raise ValueError(
        f"scenario = {scenario!r}: expected a preset name, a scenario file path, a dict or a Scenario"
    )
