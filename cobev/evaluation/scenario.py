"""Every Table 1 method on one scenario, through the one pipeline (``cobev.pipeline``).

``evaluate_scenario`` is ``cobev.pipeline.run_scenario`` asked for every registered method
(``cobev.pipeline.METHODS``): the same forecasts, costmaps, scores, selection and fusion the
dashboard draws, with pose noise and latency as settings (``PipelineSettings``). What a
ranking is worth is read off the true collisions (``cobev.scenarios`` oriented-box overlap with
any other agent's true box during the planning window).
"""

from __future__ import annotations

from collections.abc import Sequence

from cobev.data.recording import Recording
from cobev.pipeline import METHODS, PipelineSettings, ScenarioResult, run_scenario
from cobev.scenarios.windows import Scenario


def evaluate_scenario(
    recording: Recording,
    scenario: Scenario,
    settings: PipelineSettings = PipelineSettings(),
    methods: Sequence[tuple[str, int]] | None = None,
    cache=None,
) -> ScenarioResult:
    """Every Table 1 row (``methods``, default all of METHODS) on one scenario."""
    from dataclasses import replace

    keys = list(METHODS) if methods is None else list(methods)
    return run_scenario(recording, None, scenario, replace(settings, all_modes=False), cache,
                        methods=keys)
