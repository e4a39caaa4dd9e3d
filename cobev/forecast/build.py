"""Build forecaster training samples from scenes (synthetic by default, or a data root).

Default source: the synthetic presets generated with **training seeds** (1000, 1001, ...),
disjoint from the seed-0 scenes of the built-in root that ``cobev evaluate`` uses, so the
evaluation scenarios are held out from training by construction. The held-out split for the
reported metrics is by time block within the training recordings (``split_held_out``: windows
never overlap across the split).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from cobev.config import SimConfig
from cobev.forecast.dataset import ForecastSamples, scenario_samples
from cobev.forecast.model import ForecastConfig

#: Synthetic scene names (``cobev.data.synthetic.SCENES``).
SYNTHETIC_PRESETS = ("SYN_Intersection", "SYN_Roundabout", "SYN_Merge")


@dataclass(frozen=True)
class BuildConfig:
    """Which scenarios become samples.

    Attributes:
        scenarios_per_recording: seeded sample of scenarios per recording.
        stride_frames: frames between scenario windows.
        include_supporters: also learn from the supporters' views (not only the ego's).
        gt_vision_share: share of samples observed with ground-truth vision (``scenario_samples``).
        seed: sampling seed.
    """

    scenarios_per_recording: int = 150
    stride_frames: int = 10
    include_supporters: bool = True
    gt_vision_share: float = 0.0
    seed: int = 0


def samples_from_recordings(
    recordings: Iterable, cfg: ForecastConfig, bcfg: BuildConfig, sim: SimConfig | None = None,
    progress: bool = True, first_source: int = 0,
) -> ForecastSamples:
    """Samples of a seeded subset of each recording's scenarios.

    ``source`` = ``first_source`` + the recording's position in ``recordings``; it also seeds
    the recording's scenario draw, so give recordings of different sets distinct sources.
    """
    from cobev.scenarios.windows import WindowConfig, make_scenarios

    sim = sim or SimConfig()
    parts = []
    for source, rec in enumerate(recordings, start=first_source):
        scen = make_scenarios(rec, WindowConfig(stride_frames=bcfg.stride_frames), seed=bcfg.seed)
        rng = np.random.default_rng(np.random.SeedSequence([bcfg.seed, source]))
        pick = rng.permutation(len(scen))[: bcfg.scenarios_per_recording]
        chosen = [scen[i] for i in np.sort(pick)]
        if not bcfg.include_supporters:
            import dataclasses

            chosen = [dataclasses.replace(s, comm=(), comm_ids=()) for s in chosen]
        part = scenario_samples(rec, chosen, cfg, sim, source, bcfg.gt_vision_share, bcfg.seed)
        parts.append(part)
        if progress:
            print(f"  {rec.scene}/{rec.name}: {len(part)} samples from {len(chosen)} scenarios", flush=True)
    if not parts:
        h, w = sim.grid.size
        return ForecastSamples(
            np.zeros((0, cfg.num_inputs, h, w), np.uint8), np.zeros((0, cfg.horizon, h, w), np.uint8),
            np.zeros(0, np.int64), np.zeros(0, np.int64),
        )
    return ForecastSamples.concatenate(parts)


def synthetic_recordings(seeds: Iterable[int], duration_s: float, presets=SYNTHETIC_PRESETS):
    """Recordings of the synthetic presets at training seeds (never seed 0, the eval root)."""
    from cobev.data.synthetic import generate_scene

    for seed in seeds:
        if seed == 0:
            raise ValueError("seed 0 is the evaluation root's; train on other seeds")
        for name in presets:
            rec, _ = generate_scene(name, seed=seed, duration_s=duration_s)
            yield rec


def root_recordings(root, scenes=None):
    """Every recording of ``scenes`` (default all) of a DataRoot."""
    for scene in scenes or root.scenes():
        for name in root.recordings(scene):
            yield root.load(scene, name)


def location_recordings(roots, scenes=None) -> dict[str, list]:
    """{scene: loader of its recordings} over several DataRoots (a scene in two roots, e.g. the
    v1.0 and v1.2 releases of one place, is one location). ``scenes`` filters (None = all)."""
    out: dict[str, list] = {}
    for root in roots:
        for scene in root.scenes():
            if scenes is None or scene in scenes:
                out.setdefault(scene, []).append(root)
    return out


def synthetic_locations(seeds: Iterable[int], duration_s: float) -> dict[str, list]:
    """{preset scene name: [(seed, duration_s), ...]}: the synthetic presets at training seeds."""
    seeds = list(seeds)
    if 0 in seeds:
        raise ValueError("seed 0 is the evaluation root's; train on other seeds")
    return {name: [(int(s), float(duration_s)) for s in seeds] for name in SYNTHETIC_PRESETS}


def load_location(scene: str, sources: list):
    """Recordings of one location: DataRoots (every recording of ``scene``) or synthetic
    (seed, duration_s) pairs."""
    from cobev.data.synthetic import generate_scene

    for src in sources:
        if isinstance(src, tuple):
            yield generate_scene(scene, seed=src[0], duration_s=src[1])[0]
        else:
            for name in src.recordings(scene):
                yield src.load(scene, name)
